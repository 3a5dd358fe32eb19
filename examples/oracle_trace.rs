//! Flies one episode with the oracle and logs the tracker's every step
//! (`RUST_LOG=navbridge::oracle=trace`):
//! `cargo run --release --example oracle_trace -- ENV EPISODE_SEED [PRESET]`.

use navbridge::controller::Controller;
use navbridge::env::{Env, EnvConfig};
use navbridge::eval::run_episode;
use navbridge::oracle::{Follower, OracleConfig};
use navbridge::world::generate::Knobs;
use navbridge::world::EnvKind;

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args: Vec<String> = std::env::args().collect();
    let env: EnvKind = args.get(1).map(String::as_str).unwrap_or("IV").parse()?;
    let seed: u64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(7);
    let preset = args.get(3).map(|s| s.parse()).transpose()?;
    let cfg = EnvConfig::default().with_realism_preset(preset)?;
    let mut e = Env::new(cfg.clone(), vec![env.scenario()], Knobs::default())?;
    let spec = e.draw(seed)?;
    println!("start {:?} goal {:?}", spec.start, spec.goal);
    let mut oracle = Follower::for_env(&cfg, OracleConfig::default());
    let r = run_episode(
        &mut e,
        &mut oracle as &mut dyn Controller,
        spec,
        false,
        None,
    )?;
    let s = e.state();
    println!(
        "{:?} after {} steps at [{:.2} {:.2} {:.2}] speed {:.2}, contact {:?}",
        r.outcome,
        r.steps,
        s.position.x,
        s.position.y,
        s.position.z,
        s.speed,
        e.last_contact()
    );
    for (k, q) in oracle.path().iter().enumerate() {
        println!("vertex {k}: [{:.2} {:.2} {:.2}]", q.x, q.y, q.z);
    }
    Ok(())
}
