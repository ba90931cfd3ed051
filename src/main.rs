//! The `imface` command-line program.
mod cli;

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`imface eval ... | head -1`) would
    // panic; with the default action the program ends as other command-line tools do. Its
    // outputs are written (atomically) before anything is printed, so nothing is lost.
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a valid action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    cli::run()
}
