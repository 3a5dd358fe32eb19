//! Bridge benchmarks (docs/benchmarks.md, "Bridge"):
//! - `sensor_to_setpoint`: one telemetry burst (35 DISTANCE_SENSOR,
//!   LOCAL_POSITION_NED, ATTITUDE) from wire bytes to the encoded setpoint
//!   frame: decode, telemetry cache, observation, controller, setpoint,
//!   encode, with the controller the bridge flies by default, the bundled
//!   FRSVG(0) (`Choice::Bundled`). Also printed as p50/p99 over 20 000 runs.
//!   `sensor_to_setpoint_reactive` is the same with the reactive baseline,
//!   for the share of the policy's forward pass.
//! - `decode`: MAVLink decode throughput on a recorded-like stream (the same
//!   bytes `benches/decode_pymavlink.py` times with pymavlink); the stream is
//!   written to target/bridge-bench-stream.bin. The figure to compare with
//!   pymavlink is the printed median of 25 whole-stream passes, the
//!   statistic the Python script prints too.
//! - `hostile_ingest`: well-formed frames with hostile values (tests/hostile:
//!   NaN, ±inf, extremes, zero-norm quaternions, time going backwards) from
//!   wire bytes through the decoder into the telemetry cache's checks, in
//!   batches of 100 000 frames; at least 1 M frames are measured, and a
//!   timed run of exactly 1 M frames is printed as frames/s.

#[path = "../tests/integration/hostile/mod.rs"]
mod hostile;

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use navbridge::bridge::telemetry::TelemetryCache;
use navbridge::bridge::{offboard, Pilot};
use navbridge::controller::{Aids, Choice, Controller};
use navbridge::env::EnvConfig;
use navbridge::link::dialect::{self, MavAutopilot, MavModeFlag, MavState, MavType};
use navbridge::link::ranges::distance_sensor;
use navbridge::link::{decode_all, encode_v2, Msg, SysComp};

fn burst(seq: &mut u8, t_ms: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut push = |m: &Msg, out: &mut Vec<u8>| {
        out.extend(encode_v2(1, 1, *seq, m));
        *seq = seq.wrapping_add(1);
    };
    push(
        &Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: 6 << 16,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
        &mut out,
    );
    push(
        &Msg::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
            time_boot_ms: t_ms,
            x: 10.0,
            y: -3.0,
            z: -8.0,
            vx: 2.0,
            vy: 0.5,
            vz: 0.0,
        }),
        &mut out,
    );
    push(
        &Msg::ATTITUDE(dialect::ATTITUDE_DATA {
            time_boot_ms: t_ms,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.3,
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
        }),
        &mut out,
    );
    for i in 0..35 {
        let r = 2.0 + (i as f32 * 0.37 + t_ms as f32 * 1e-3).sin().abs() * 8.0;
        push(&distance_sensor(t_ms, i, r, 10.0), &mut out);
    }
    out
}

fn pipeline(
    bytes: &[u8],
    tel: &mut TelemetryCache,
    pilot: &mut Pilot,
    goal: &nalgebra::Point3<f32>,
) -> Vec<u8> {
    let now = tokio::time::Instant::now();
    for (h, m) in decode_all(bytes) {
        tel.update(SysComp::sender(&h), &m, now);
    }
    let sp = pilot.decide(tel, goal).expect("fresh telemetry");
    encode_v2(1, 191, 0, &offboard::message(&sp, SysComp::new(1, 1), 0))
}

/// The burst-to-setpoint pipeline with `controller`, as p50/p99 by hand
/// (criterion reports means) and as criterion bench `name`.
fn bench_pipeline(c: &mut Criterion, name: &str, controller: Box<dyn Controller>) {
    let env = EnvConfig::default();
    let mut pilot = Pilot::new(controller, &env);
    let mut tel = TelemetryCache::default();
    let mut seq = 0u8;
    // 200 s apart: when the 64 bursts wrap around, time steps back far
    // enough to read as an autopilot reboot (accepted), not as a replay.
    let bursts: Vec<Vec<u8>> = (0..64).map(|k| burst(&mut seq, k * 200_000)).collect();
    let goal = nalgebra::Point3::new(150.0, 40.0, 10.0);
    let mut samples = Vec::with_capacity(20_000);
    for k in 0..20_000 {
        let b = &bursts[k % bursts.len()];
        let t = Instant::now();
        let out = pipeline(b, &mut tel, &mut pilot, &goal);
        samples.push(t.elapsed().as_nanos() as u64);
        std::hint::black_box(out);
    }
    samples.sort_unstable();
    let p = |q: f64| samples[((samples.len() as f64 - 1.0) * q) as usize] as f64 / 1000.0;
    eprintln!(
        "{name} ({} bytes, 38 frames in, 1 frame out): p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        bursts[0].len(),
        p(0.5),
        p(0.99),
        p(1.0)
    );
    let mut k = 0;
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            pipeline(&bursts[k % bursts.len()], &mut tel, &mut pilot, &goal)
        })
    });
}

fn sensor_to_setpoint(c: &mut Criterion) {
    let env = EnvConfig::default();
    let bundled = Choice::Bundled
        .build(&env)
        .expect("the bundled policy loads");
    bench_pipeline(c, "sensor_to_setpoint", bundled);
    let reactive = Choice::Reactive.build(&env).expect("reactive");
    bench_pipeline(c, "sensor_to_setpoint_reactive", reactive);
    // The bundled policy with the mapper's escape (`--escape`): the map,
    // A* every 4 steps and, once the stationary bench vehicle has stalled
    // for 20 steps, the mapper's flight beside the policy's step.
    let escaping = Aids {
        escape: true,
        governor: false,
        guide: false,
    }
    .wrap(Choice::Bundled.build(&env).expect("bundled"), &env);
    bench_pipeline(c, "sensor_to_setpoint_escape", escaping);
}

fn decode(c: &mut Criterion) {
    let mut seq = 0u8;
    let mut stream = Vec::new();
    for k in 0..200 {
        stream.extend(burst(&mut seq, k * 100));
    }
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bridge-bench-stream.bin");
    if let Err(e) = std::fs::write(&path, &stream) {
        eprintln!("cannot write {}: {e}", path.display());
    }
    let frames = decode_all(&stream).len();
    eprintln!(
        "decode stream: {} bytes, {frames} frames -> {}",
        stream.len(),
        path.display()
    );
    // The statistic the pymavlink script prints: the median of 25 passes.
    let mut passes: Vec<f64> = (0..25)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(decode_all(std::hint::black_box(&stream)).len());
            t.elapsed().as_secs_f64()
        })
        .collect();
    passes.sort_by(f64::total_cmp);
    let median = passes[passes.len() / 2];
    eprintln!(
        "navbridge decode_all: {} bytes, {frames} frames, median of 25: {:.3} ms = {:.1} MB/s",
        stream.len(),
        median * 1e3,
        stream.len() as f64 / median / 1e6
    );
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Bytes(stream.len() as u64));
    g.bench_function("navbridge_decode_all", |b| {
        b.iter(|| decode_all(std::hint::black_box(&stream)).len())
    });
    g.finish();
}

/// 100 000 hostile frames (specs drawn by proptest's deterministic runner),
/// encoded back to back.
fn hostile_stream() -> Vec<u8> {
    use proptest::strategy::{Strategy, ValueTree};
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let specs = proptest::collection::vec(hostile::spec(), 100_000)
        .new_tree(&mut runner)
        .expect("specs")
        .current();
    let mut b = hostile::Builder::default();
    let mut out = encode_v2(1, 1, 0, &hostile::heartbeat());
    for (k, s) in specs.iter().enumerate() {
        let f = b.build(s);
        out.extend(encode_v2(f.from.system, f.from.component, k as u8, &f.msg));
    }
    out
}

/// Decodes `bytes` and folds every frame into a fresh cache; returns the
/// frames rejected.
fn ingest(bytes: &[u8]) -> u64 {
    let mut tel = TelemetryCache::locked_to(Some(1));
    let now = tokio::time::Instant::now();
    for (h, m) in navbridge::link::signing::decode_checked(bytes, None) {
        tel.update(SysComp::sender(&h), &m, now);
    }
    tel.rejected.values().sum()
}

fn hostile_ingest(c: &mut Criterion) {
    let stream = hostile_stream();
    let frames = decode_all(&stream).len() as u64;
    let t = Instant::now();
    let mut rejected = 0;
    let mut total = 0;
    while total < 1_000_000 {
        rejected += ingest(&stream);
        total += frames;
    }
    let s = t.elapsed().as_secs_f64();
    eprintln!(
        "hostile_ingest: {total} frames ({rejected} rejected) in {s:.2} s = {:.0} frames/s",
        total as f64 / s
    );
    let mut g = c.benchmark_group("hostile_ingest");
    g.throughput(Throughput::Elements(frames));
    g.sample_size(10);
    g.bench_function("decode_check_fold_100k", |b| {
        b.iter(|| ingest(std::hint::black_box(&stream)))
    });
    g.finish();
}

criterion_group!(benches, sensor_to_setpoint, decode, hostile_ingest);
criterion_main!(benches);
