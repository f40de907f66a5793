//! The `batchsim` binary: parse, dispatch, map errors to exit codes (2, or
//! 128 + the signal for a stop on request, `batchsim::stop`). A thin
//! clap layer over the library: `cli` holds every argument struct,
//! `commands` one file per subcommand.

mod cli;
mod commands;

use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = cli::Cli::parse_args();
    match commands::run(cli) {
        Ok(code) => code,
        Err(err) => {
            // A stop on request is not an error: what was saved, and how to
            // continue; it ends as the signal would have (128 + it).
            if let Some(e @ batchsim::Error::Stopped { signal, .. }) = err.downcast_ref() {
                eprintln!("{e}");
                return ExitCode::from((128 + signal).clamp(0, 255) as u8);
            }
            eprintln!("error: {err}");
            // A typed error that already says its cause (`path: reason`)
            // does not get the same reason again as a cause line.
            let mut said = err.to_string();
            for cause in err.chain().skip(1) {
                let text = cause.to_string();
                if !said.ends_with(&text) {
                    eprintln!("  caused by: {text}");
                }
                said = text;
            }
            ExitCode::from(2)
        }
    }
}
