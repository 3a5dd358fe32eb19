//! The SITL's endpoints with fault injection. Each `--mavlink` address is
//! one socket, listener or port: `udpout` sends to a fixed peer and hears
//! replies on the same socket; `udpin` listens and replies to the latest
//! sender (it cannot send before a datagram arrives). One frame per
//! datagram, so that loss and duplication act on messages. The byte
//! streams ([`stream`]): `tcpin` serves one client at a time (a new one
//! replaces the old, as a flight controller's TCP port does), `tcpout`
//! connects and reconnects, `serial:DEVICE:BAUD` opens a serial port or
//! pseudo-terminal; on them too faults act per frame. Faults act in both
//! directions. With a signing key (given, or received in SETUP_SIGNING)
//! frames are signed on the way out and checked on the way in
//! ([`crate::link::signing`]), on every transport.
//!
//! Latency is vehicle time: frames wait on the [`VehicleClock`] the tick
//! loop advances, not on the wall clock, so `--latency-ms 100` is 100 ms of
//! the vehicle's time at any `--speed` (and on a loaded machine that slows
//! the simulation down). It is counted in whole ticks: a frame the vehicle
//! sends at tick t leaves after tick t + latency; a frame heard between
//! ticks t and t + dt is handed to the vehicle after tick t + latency, as a
//! zero-latency one is after tick t.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tokio::net::UdpSocket;
use tokio::sync::{mpsc, watch};

use crate::link::signing::{decode_checked, SigningSlot};
use crate::link::{Address, AddressKind, LinkError, Msg};

mod stream;

/// Link faults, all off by default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkFaults {
    /// Probability that a datagram is dropped, each direction.
    pub loss: f32,
    /// Added one-way delay, each direction, vehicle time.
    pub latency: Duration,
    /// Probability that a datagram is delivered twice.
    pub duplicate: f32,
}

/// The SITL's vehicle time, s, as the tick loop publishes it after each
/// tick (wall time would stretch with `--speed`).
#[derive(Clone)]
pub struct VehicleClock(watch::Receiver<f64>);

impl VehicleClock {
    /// The vehicle time of the last tick, s.
    pub fn now(&self) -> f64 {
        *self.0.borrow()
    }

    /// Waits until vehicle time reaches `due`; false once the SITL stopped.
    pub async fn until(&mut self, due: f64) -> bool {
        due <= self.now() || self.0.wait_for(|t| *t >= due).await.is_ok()
    }
}

/// When a frame sent or heard at vehicle time `now` is due, vehicle time:
/// at once without latency.
fn due_at(faults: &LinkFaults, now: f64) -> f64 {
    if faults.latency.is_zero() {
        f64::NEG_INFINITY
    } else {
        now + faults.latency.as_secs_f64()
    }
}

/// A frame and the vehicle time it may leave at.
type Queued = (f64, Vec<u8>);

/// A received message and where it came from.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// Which endpoint heard it.
    pub endpoint: usize,
    /// Its header.
    pub header: mavlink::MavHeader,
    /// The decoded frame.
    pub msg: Msg,
}

/// Whom an endpoint can send to right now.
enum Reach {
    /// A UDP peer, once known.
    Udp(Arc<Mutex<Option<SocketAddr>>>),
    /// A byte stream, while connected.
    Stream(Arc<std::sync::atomic::AtomicBool>),
}

impl Reach {
    fn can_send(&self) -> bool {
        match self {
            Reach::Udp(p) => p.lock().expect("peer lock").is_some(),
            Reach::Stream(c) => c.load(std::sync::atomic::Ordering::Relaxed),
        }
    }
}

struct Endpoint {
    reach: Reach,
    out: mpsc::UnboundedSender<Queued>,
}

/// All endpoints of one SITL.
pub struct Transport {
    endpoints: Vec<Endpoint>,
    faults: LinkFaults,
    rng: Mutex<ChaCha8Rng>,
    local: Vec<SocketAddr>,
    signing: SigningSlot,
    clock: watch::Sender<f64>,
}

impl Transport {
    /// Binds every address; received messages go to `incoming`.
    pub async fn bind(
        addresses: &[Address],
        faults: LinkFaults,
        rng: ChaCha8Rng,
        incoming: mpsc::Sender<Incoming>,
        signing: SigningSlot,
    ) -> Result<Transport, LinkError> {
        let mut endpoints = Vec::new();
        let mut local = Vec::new();
        let rng_rx = Arc::new(Mutex::new(crate::seed::split(&rng)));
        let (clock_tx, clock_rx) = watch::channel(0.0f64);
        let clock = VehicleClock(clock_rx);
        for (index, a) in addresses.iter().enumerate() {
            let open = |source| LinkError::Open {
                address: a.to_string(),
                source,
            };
            if !matches!(a.kind, AddressKind::UdpIn(_) | AddressKind::UdpOut(_)) {
                let (tx, rx) = mpsc::unbounded_channel::<Queued>();
                let deliver =
                    Deliver::new(index, &faults, &rng_rx, incoming.clone(), &signing, &clock);
                let (connected, addr) = stream::open(a, rx, deliver, clock.clone())
                    .await
                    .map_err(open)?;
                local.push(addr);
                endpoints.push(Endpoint {
                    reach: Reach::Stream(connected),
                    out: tx,
                });
                continue;
            }
            let (bind, peer) = match &a.kind {
                AddressKind::UdpIn(addr) => (*addr, None),
                AddressKind::UdpOut(addr) => {
                    let any: SocketAddr = if addr.is_ipv4() {
                        "0.0.0.0:0".parse().expect("literal")
                    } else {
                        "[::]:0".parse().expect("literal")
                    };
                    (any, Some(*addr))
                }
                _ => unreachable!("streams are opened above"),
            };
            let socket = Arc::new(UdpSocket::bind(bind).await.map_err(open)?);
            local.push(socket.local_addr().map_err(open)?);
            let peer = Arc::new(Mutex::new(peer));
            let fixed = matches!(a.kind, AddressKind::UdpOut(_));
            // Receiver: datagram -> (loss, latency) -> decoded messages.
            tokio::spawn(receive_loop(
                Arc::clone(&socket),
                Arc::clone(&peer),
                fixed,
                Deliver::new(index, &faults, &rng_rx, incoming.clone(), &signing, &clock),
            ));
            // Sender: frames leave in order once due.
            let (tx, mut rx) = mpsc::unbounded_channel::<Queued>();
            let s = socket;
            let p = Arc::clone(&peer);
            let mut clock = clock.clone();
            tokio::spawn(async move {
                while let Some((due, bytes)) = rx.recv().await {
                    if !clock.until(due).await {
                        return;
                    }
                    let dest = *p.lock().expect("peer lock");
                    if let Some(dest) = dest {
                        // A peer that is not (yet) listening is normal for UDP.
                        let _ = s.send_to(&bytes, dest).await;
                    }
                }
            });
            endpoints.push(Endpoint {
                reach: Reach::Udp(peer),
                out: tx,
            });
        }
        Ok(Transport {
            endpoints,
            faults,
            rng: Mutex::new(rng),
            local,
            signing,
            clock: clock_tx,
        })
    }

    /// Publishes the vehicle time of the tick just run: frames due by then
    /// leave (and are handed over).
    pub fn advance(&self, now: f64) {
        self.clock.send_replace(now);
    }

    /// The signing in force (shared with the receive tasks).
    pub fn signing(&self) -> &SigningSlot {
        &self.signing
    }

    /// The local address of each endpoint, in order (for `tcpout` the
    /// server's, for a serial port 0.0.0.0:0).
    pub fn local_addrs(&self) -> &[SocketAddr] {
        &self.local
    }

    /// Sends one frame on every endpoint (subject to faults), at vehicle
    /// time `now`.
    pub fn broadcast(&self, frame: &[u8], now: f64) {
        for i in 0..self.endpoints.len() {
            self.send(i, frame, now);
        }
    }

    /// Sends one frame on endpoint `i` (subject to faults), at vehicle
    /// time `now`.
    pub fn send(&self, i: usize, frame: &[u8], now: f64) {
        let Some(ep) = self.endpoints.get(i) else {
            return;
        };
        if !ep.reach.can_send() {
            return;
        }
        let copies = {
            let mut rng = self.rng.lock().expect("rng lock");
            if self.faults.loss > 0.0 && rng.random::<f32>() < self.faults.loss {
                0
            } else if self.faults.duplicate > 0.0 && rng.random::<f32>() < self.faults.duplicate {
                2
            } else {
                1
            }
        };
        let due = due_at(&self.faults, now);
        for _ in 0..copies {
            let _ = ep.out.send((due, frame.to_vec()));
        }
    }

    /// Number of endpoints.
    pub fn len(&self) -> usize {
        self.endpoints.len()
    }

    /// Whether there are no endpoints.
    pub fn is_empty(&self) -> bool {
        self.endpoints.is_empty()
    }
}

/// Hands received frames to the SITL through the receive faults (loss
/// and duplication per call, constant latency, so order is kept) and the
/// signing check.
#[derive(Clone)]
struct Deliver {
    faults: LinkFaults,
    rng: Arc<Mutex<ChaCha8Rng>>,
    queue: mpsc::UnboundedSender<(f64, Vec<(mavlink::MavHeader, Msg)>)>,
    incoming: mpsc::Sender<Incoming>,
    signing: SigningSlot,
    clock: VehicleClock,
}

impl Deliver {
    /// A delivery to `incoming` for endpoint `index`, with its own task.
    fn new(
        index: usize,
        faults: &LinkFaults,
        rng: &Arc<Mutex<ChaCha8Rng>>,
        incoming: mpsc::Sender<Incoming>,
        signing: &SigningSlot,
        clock: &VehicleClock,
    ) -> Deliver {
        let (queue, mut drx) = mpsc::unbounded_channel::<(f64, Vec<(mavlink::MavHeader, Msg)>)>();
        let deliver = incoming.clone();
        let mut wait = clock.clone();
        tokio::spawn(async move {
            while let Some((due, msgs)) = drx.recv().await {
                if !wait.until(due).await {
                    return;
                }
                for (header, msg) in msgs {
                    let inc = Incoming {
                        endpoint: index,
                        header,
                        msg,
                    };
                    if deliver.send(inc).await.is_err() {
                        return;
                    }
                }
            }
        });
        Deliver {
            faults: faults.clone(),
            rng: Arc::clone(rng),
            queue,
            incoming,
            signing: signing.clone(),
            clock: clock.clone(),
        }
    }

    /// The messages of `bytes` that the signing in force accepts.
    fn decode(&self, bytes: &[u8]) -> Vec<(mavlink::MavHeader, Msg)> {
        decode_checked(bytes, self.signing.current().as_deref())
    }

    /// Whether the SITL has stopped listening.
    fn closed(&self) -> bool {
        self.incoming.is_closed()
    }

    /// Draws this delivery's faults: (dropped, duplicated).
    fn draw(&self) -> (bool, bool) {
        let mut r = self.rng.lock().expect("rng lock");
        let drop = self.faults.loss > 0.0 && r.random::<f32>() < self.faults.loss;
        let dup = self.faults.duplicate > 0.0 && r.random::<f32>() < self.faults.duplicate;
        (drop, dup)
    }

    /// Queues `msgs` (twice if `dup`) for delivery after the latency,
    /// counted from the last tick.
    fn enqueue(&self, msgs: Vec<(mavlink::MavHeader, Msg)>, dup: bool) {
        let due = due_at(&self.faults, self.clock.now());
        if dup {
            let _ = self.queue.send((due, msgs.clone()));
        }
        let _ = self.queue.send((due, msgs));
    }

    /// Both: loss, then duplication and latency.
    fn push(&self, msgs: Vec<(mavlink::MavHeader, Msg)>) {
        let (drop, dup) = self.draw();
        if !drop {
            self.enqueue(msgs, dup);
        }
    }
}

async fn receive_loop(
    socket: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    fixed_peer: bool,
    deliver: Deliver,
) {
    let mut buf = vec![0u8; 65536];
    loop {
        let (n, from) = match socket.recv_from(&mut buf).await {
            Ok(x) => x,
            Err(e) => {
                // ICMP "port unreachable" from a peer that is not up yet.
                tracing::trace!("udp endpoint: {e}");
                if deliver.closed() {
                    return;
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
                continue;
            }
        };
        if deliver.closed() {
            return;
        }
        let (drop, dup) = deliver.draw();
        if drop {
            continue;
        }
        let msgs = deliver.decode(&buf[..n]);
        if msgs.is_empty() {
            continue;
        }
        if !fixed_peer {
            *peer.lock().expect("peer lock") = Some(from);
        }
        deliver.enqueue(msgs, dup);
    }
}
