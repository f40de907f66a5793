//! The `batchsim` binary: parse, dispatch, map errors to exit codes. A thin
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
