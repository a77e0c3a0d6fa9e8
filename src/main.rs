//! The `lfd` binary: maps `run()` to an exit code. Each subcommand lives in `commands/`.

/// `eprintln!` that never panics: a closed stderr (`lfd run … 2>&1 | head -1`) only stops the printing,
/// never the run.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// `println!` that never panics: a closed stdout stops the printing, and the command ends with its own exit code.
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// `print!` that never panics.
macro_rules! out_raw {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($t)*);
    }};
}

mod cli;
mod commands;
mod ui;

use std::process::ExitCode;

// mimalloc: the stages allocate many small vectors (a demo's samples, decoded artifacts), which it serves faster than
// the system allocator (about 10 % of the `gmm` stage in `cargo bench --bench stages`, which uses it too).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => ExitCode::from(code as u8),
        Err(err) => {
            say!("error: {err:#}");
            ExitCode::from(cli::Code::Io as u8)
        }
    }
}
