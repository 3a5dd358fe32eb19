//! The `navbridge` command line: parses the flags, runs the subcommand
//! (src/cli/, one module each) and turns its error into an exit code:
//! 2 for bad input, 1 for anything else. See docs/ and README.md.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // Candle's matrix products follow RAYON_NUM_THREADS: one thread is
    // fastest for our small batch-1 steps and keeps results deterministic;
    // parallelism comes from episodes and environment workers instead.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match cli::Cli::parse().run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", message(&e));
            if e.chain().any(navbridge::is_input_error) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}

/// The error chain, without repeating a cause that a message already
/// quotes (our errors name their source in their own text).
fn message(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !msg.contains(&c) {
            msg.push_str(": ");
            msg.push_str(&c);
        }
    }
    msg
}
