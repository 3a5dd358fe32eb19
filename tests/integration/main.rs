//! The integration tests that drive the library, the binary and its
//! MAVLink endpoints, as one test binary: one link and one copy of the
//! dependencies' generics instead of thirteen (docs/benchmarks.md, "CI
//! time"). Each module is one concern; `cargo test --test integration
//! serve::` runs one of them. The learning tests (tests/learn.rs,
//! tests/train_smoke.rs) stay binaries of their own: they pin the rayon
//! pool's size for the process.

mod hostile;
mod support;

mod bridge_sitl;
mod cli;
mod cli_mavlink;
mod episodes;
mod fuzz;
mod mission;
mod obstacles;
mod params;
mod serve;
mod signing;
mod spoof;
mod tcp_serial;
mod train_cli;
