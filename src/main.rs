//! The `lfd` binary: maps `run()` to an exit code. Each subcommand lives in `commands/`.

mod cli;
mod commands;
mod ui;

use std::process::ExitCode;

fn main() -> ExitCode {
    match cli::run() {
        Ok(code) => ExitCode::from(code as u8),
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(cli::Code::Io as u8)
        }
    }
}
