//! The SITL's UDP endpoints with fault injection. Each `--mavlink` address
//! is one socket: `udpout` sends to a fixed peer and hears replies on the
//! same socket; `udpin` listens and replies to the latest sender (it cannot
//! send before a datagram arrives). One frame per datagram, so that loss
//! and duplication act on messages. Faults act in both directions. With a
//! signing key (given, or received in SETUP_SIGNING) frames are signed on
//! the way out and checked on the way in ([`crate::link::signing`]).

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::link::signing::{decode_checked, SigningSlot};
use crate::link::{Address, AddressKind, LinkError, Msg};

/// Link faults, all off by default.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkFaults {
    /// Probability that a datagram is dropped, each direction.
    pub loss: f32,
    /// Added one-way delay, each direction.
    pub latency: Duration,
    /// Probability that a datagram is delivered twice.
    pub duplicate: f32,
}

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

struct Endpoint {
    peer: Arc<Mutex<Option<SocketAddr>>>,
    out: mpsc::UnboundedSender<(Instant, Vec<u8>)>,
}

/// All endpoints of one SITL.
pub struct Transport {
    endpoints: Vec<Endpoint>,
    faults: LinkFaults,
    rng: Mutex<ChaCha8Rng>,
    local: Vec<SocketAddr>,
    signing: SigningSlot,
}

impl Transport {
    /// Binds every address; received messages that `signing` accepts go
    /// to `incoming`.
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
        for (index, a) in addresses.iter().enumerate() {
            let open = |source| LinkError::Open {
                address: a.to_string(),
                source,
            };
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
                _ => {
                    return Err(open(std::io::Error::new(
                        std::io::ErrorKind::Unsupported,
                        "the SITL speaks udpin and udpout only",
                    )))
                }
            };
            let socket = Arc::new(UdpSocket::bind(bind).await.map_err(open)?);
            local.push(socket.local_addr().map_err(open)?);
            let peer = Arc::new(Mutex::new(peer));
            let fixed = matches!(a.kind, AddressKind::UdpOut(_));
            // Receiver: datagram -> (loss, latency) -> decoded messages.
            let inbound = Inbound {
                faults: faults.clone(),
                rng: Arc::clone(&rng_rx),
                incoming: incoming.clone(),
                signing: signing.clone(),
            };
            tokio::spawn(receive_loop(
                index,
                Arc::clone(&socket),
                Arc::clone(&peer),
                fixed,
                inbound,
            ));
            // Sender: frames leave in order once due.
            let (tx, mut rx) = mpsc::unbounded_channel::<(Instant, Vec<u8>)>();
            let s = socket;
            let p = Arc::clone(&peer);
            tokio::spawn(async move {
                while let Some((due, bytes)) = rx.recv().await {
                    tokio::time::sleep_until(due).await;
                    let dest = *p.lock().expect("peer lock");
                    if let Some(dest) = dest {
                        // A peer that is not (yet) listening is normal for UDP.
                        let _ = s.send_to(&bytes, dest).await;
                    }
                }
            });
            endpoints.push(Endpoint { peer, out: tx });
        }
        Ok(Transport {
            endpoints,
            faults,
            rng: Mutex::new(rng),
            local,
            signing,
        })
    }

    /// The signing in force (shared with the receive tasks).
    pub fn signing(&self) -> &SigningSlot {
        &self.signing
    }

    /// The local address of each endpoint, in order.
    pub fn local_addrs(&self) -> &[SocketAddr] {
        &self.local
    }

    /// Sends one frame on every endpoint (subject to faults).
    pub fn broadcast(&self, frame: &[u8]) {
        for i in 0..self.endpoints.len() {
            self.send(i, frame);
        }
    }

    /// Sends one frame on endpoint `i` (subject to faults).
    pub fn send(&self, i: usize, frame: &[u8]) {
        let Some(ep) = self.endpoints.get(i) else {
            return;
        };
        if ep.peer.lock().expect("peer lock").is_none() {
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
        let due = Instant::now() + self.faults.latency;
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

/// What a receive loop does with a datagram: faults, the signing check,
/// and where the messages go.
struct Inbound {
    faults: LinkFaults,
    rng: Arc<Mutex<ChaCha8Rng>>,
    incoming: mpsc::Sender<Incoming>,
    signing: SigningSlot,
}

async fn receive_loop(
    index: usize,
    socket: Arc<UdpSocket>,
    peer: Arc<Mutex<Option<SocketAddr>>>,
    fixed_peer: bool,
    inbound: Inbound,
) {
    let Inbound {
        faults,
        rng,
        incoming,
        signing,
    } = inbound;
    let mut buf = vec![0u8; 65536];
    // Delayed delivery keeps order: one queue, constant latency.
    let (dtx, mut drx) = mpsc::unbounded_channel::<(Instant, Vec<(mavlink::MavHeader, Msg)>)>();
    let deliver = incoming.clone();
    tokio::spawn(async move {
        while let Some((due, msgs)) = drx.recv().await {
            tokio::time::sleep_until(due).await;
            for (header, msg) in msgs {
                if deliver
                    .send(Incoming {
                        endpoint: index,
                        header,
                        msg,
                    })
                    .await
                    .is_err()
                {
                    return;
                }
            }
        }
    });
    loop {
        let (n, from) = match socket.recv_from(&mut buf).await {
            Ok(x) => x,
            Err(e) => {
                // ICMP "port unreachable" from a peer that is not up yet.
                tracing::trace!("endpoint {index}: {e}");
                if incoming.is_closed() {
                    return;
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
                continue;
            }
        };
        if incoming.is_closed() {
            return;
        }
        let (drop, dup) = {
            let mut r = rng.lock().expect("rng lock");
            let drop = faults.loss > 0.0 && r.random::<f32>() < faults.loss;
            let dup = faults.duplicate > 0.0 && r.random::<f32>() < faults.duplicate;
            (drop, dup)
        };
        if drop {
            continue;
        }
        let msgs = decode_checked(&buf[..n], signing.current().as_deref());
        if msgs.is_empty() {
            continue;
        }
        if !fixed_peer {
            *peer.lock().expect("peer lock") = Some(from);
        }
        let due = Instant::now() + faults.latency;
        if dup {
            let _ = dtx.send((due, msgs.clone()));
        }
        let _ = dtx.send((due, msgs));
    }
}
