//! Flies one evaluation episode with a policy and prints the vehicle state
//! every step: `cargo run --example trace -- POLICY [ENV] [SEED] [INDEX]`.

use navbridge::controller::Controller;
use navbridge::env::{Env, EnvConfig};
use navbridge::policy::Policy;
use navbridge::seed::eval_episode_seed;
use navbridge::world::generate::Knobs;
use navbridge::world::EnvKind;

fn main() -> anyhow::Result<()> {
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("policies/frsvg0.safetensors");
    let env: EnvKind = args.get(2).map(String::as_str).unwrap_or("I").parse()?;
    let seed: u64 = args.get(3).map(|s| s.parse()).transpose()?.unwrap_or(7);
    let index: usize = args.get(4).map(|s| s.parse()).transpose()?.unwrap_or(0);
    let mut policy = Policy::load(std::path::Path::new(path))?;
    let mut e = Env::new(EnvConfig::default(), vec![env.scenario()], Knobs::default())?;
    let spec = e.draw(eval_episode_seed(seed, 0, index))?;
    println!("start {:?} goal {:?}", spec.start, spec.goal);
    let mut obs = e.reset_to(spec);
    policy.reset();
    loop {
        let a = policy.act(&obs);
        let r = e.step(a)?;
        let s = e.state();
        println!(
            "{:4} action [{:+.2} {:+.2} {:+.2}] pos [{:7.1} {:7.1} {:5.1}] speed {:.2} reward {:+.2} {:?}",
            e.steps(),
            a[0],
            a[1],
            a[2],
            s.position.x,
            s.position.y,
            s.position.z,
            s.speed,
            r.reward,
            r.outcome
        );
        obs = r.observation;
        if r.outcome.is_done() {
            break;
        }
    }
    Ok(())
}
