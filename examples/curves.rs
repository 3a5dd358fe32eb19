//! Draws several training runs' learning curves on shared axes (the
//! paper's Fig. 9) from their `metrics.csv` files.
//!
//! ```sh
//! cargo run --release --example curves -- docs/img/learning/fig9.png \
//!     FRSVG0=results/learning/frsvg0-metrics.csv \
//!     RSVG0=results/learning/rsvg0-metrics.csv \
//!     DDPG=results/learning/ddpg-metrics.csv
//! ```

use std::path::{Path, PathBuf};
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((png, runs)) = args.split_first() else {
        eprintln!("usage: curves OUT.png LABEL=metrics.csv...");
        return ExitCode::from(2);
    };
    let mut parsed: Vec<(String, PathBuf)> = Vec::new();
    for r in runs {
        let Some((label, csv)) = r.split_once('=') else {
            eprintln!("error: {r:?} is not LABEL=metrics.csv");
            return ExitCode::from(2);
        };
        if !Path::new(csv).is_file() {
            eprintln!("error: {csv}: no such file");
            return ExitCode::from(2);
        }
        parsed.push((label.to_string(), PathBuf::from(csv)));
    }
    if parsed.is_empty() {
        eprintln!("usage: curves OUT.png LABEL=metrics.csv...");
        return ExitCode::from(2);
    }
    let runs: Vec<(&str, &Path)> = parsed
        .iter()
        .map(|(l, p)| (l.as_str(), p.as_path()))
        .collect();
    match navbridge::learn::metrics::plot_curves(&runs, Path::new(png), "training") {
        Ok(()) => {
            println!("wrote {png}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
