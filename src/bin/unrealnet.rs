//! The `unrealnet` command: parses arguments, runs the library, prints errors.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = unrealnet::cli::Cli::parse();
    unrealnet::logging::init();
    match unrealnet::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
