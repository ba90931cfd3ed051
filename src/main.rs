//! The `imface` command-line program.
mod cli;

fn main() -> std::process::ExitCode {
    // Rust ignores SIGPIPE, so printing into a closed pipe (`imface eval ... | head -1`) would
    // panic; with the default action the program ends as other command-line tools do. Every
    // output is written atomically and long jobs resume, so an ended run loses no finished
    // work (a closed stderr pipe, `imface train 2>&1 | head`, ends it too: resume it).
    #[cfg(unix)]
    // SAFETY: called first in main, before any thread exists; SIG_DFL is a valid action.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    cli::run()
}
