//! The MPI calls behind [`super::Group`], on `MPI_COMM_WORLD` through rsmpi. MPI is called
//! from the main thread only (the training's worker threads never touch it), so the library
//! is asked for `MPI_THREAD_FUNNELED`. Errors are MPI's default: fatal, ending the job.
use super::Group;
use imface_run::error::{Result, err};
use mpi::collective::SystemOperation;
use mpi::environment::Universe;
use mpi::topology::{Communicator, SimpleCommunicator};
use mpi::traits::Root;

/// Broadcasts travel in pieces of at most this many bytes (MPI counts are 32-bit).
const PIECE: usize = 1 << 30;

/// Starts MPI (or reports it started elsewhere): the universe to keep alive and this process's
/// place in the world.
pub(super) fn initialize() -> Result<(Universe, Group)> {
    let (universe, _) =
        mpi::initialize_with_threading(mpi::Threading::Funneled).ok_or_else(|| {
            err!("MPI was already started in this process (imface starts it once, for training)")
        })?;
    let world = universe.world();
    let group = Group {
        rank: world.rank() as usize,
        size: world.size() as usize,
    };
    Ok((universe, group))
}

fn world() -> SimpleCommunicator {
    SimpleCommunicator::world()
}

/// `values` summed over the ranks onto rank 0 (MPI's reduction tree), then rank 0's sums sent
/// to every rank, so all ranks hold the same bits.
pub(super) fn sum_to_all(rank: usize, values: &mut [f64]) {
    let world = world();
    let root = world.process_at_rank(0);
    let mine = values.to_vec();
    if rank == 0 {
        root.reduce_into_root(&mine[..], values, SystemOperation::sum());
    } else {
        root.reduce_into(&mine[..], SystemOperation::sum());
    }
    root.broadcast_into(values);
}

/// `root`'s bytes on every rank: their length, then the bytes in pieces.
pub(super) fn broadcast_from(root: usize, rank: usize, mut bytes: Vec<u8>) -> Vec<u8> {
    let world = world();
    let from = world.process_at_rank(root as i32);
    let mut len = bytes.len() as u64;
    from.broadcast_into(&mut len);
    if rank != root {
        bytes = vec![0u8; len as usize];
    }
    for piece in bytes.chunks_mut(PIECE) {
        from.broadcast_into(piece);
    }
    bytes
}

/// Ends every process of the job with `code`.
pub(super) fn abort(code: i32) -> ! {
    world().abort(code)
}
