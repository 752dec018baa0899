//! The `derma` command line: parses arguments, runs the command, prints errors as one line.
use std::process::ExitCode;

fn main() -> ExitCode {
    match derma::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", derma::cli::error_line(&e));
            ExitCode::FAILURE
        }
    }
}
