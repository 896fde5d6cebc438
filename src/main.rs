use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = hoi::cli::Cli::parse();
    match hoi::cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
