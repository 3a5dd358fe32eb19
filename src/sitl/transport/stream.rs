//! The SITL's byte-stream endpoints: `tcpin` (one client at a time; a new
//! one replaces the old), `tcpout` (connects, and reconnects after a drop)
//! and `serial:DEVICE:BAUD` (a serial port or a pseudo-terminal; reopened
//! after an error). Frames are cut from the stream by `mavlink`'s own
//! reader; every frame goes through the signing check and the endpoint's
//! receive faults.

use std::io;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::{Deliver, Queued, VehicleClock};
use crate::link::{Address, AddressKind, Msg};
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, Mutex};

type Reader = Box<dyn AsyncRead + Send + Unpin>;
type Writer = Box<dyn AsyncWrite + Send + Unpin>;

/// How long to wait before connecting or opening again.
const RETRY: Duration = Duration::from_millis(200);

/// The current connection's write side, shared by the reader that owns
/// it and the one writer task.
#[derive(Clone, Default)]
struct Current {
    writer: Arc<Mutex<Option<Writer>>>,
    connected: Arc<AtomicBool>,
    /// Which connection is current (a replaced one must not clear it).
    generation: Arc<AtomicU64>,
}

/// Opens the stream endpoint `a`: frames queued on `out` are written to
/// whoever is connected, frames read go to `deliver`. Returns the flag
/// that says whether someone is connected, and the local address
/// (`tcpout`: the server's; serial: 0.0.0.0:0).
pub(super) async fn open(
    a: &Address,
    out: mpsc::UnboundedReceiver<Queued>,
    deliver: Deliver,
    clock: VehicleClock,
) -> io::Result<(Arc<AtomicBool>, SocketAddr)> {
    let current = Current::default();
    let addr = match &a.kind {
        AddressKind::TcpIn(addr) => {
            let listener = TcpListener::bind(addr).await?;
            let local = listener.local_addr()?;
            tokio::spawn(accept_loop(listener, current.clone(), deliver));
            local
        }
        AddressKind::TcpOut(addr) => {
            tokio::spawn(connect_loop(*addr, current.clone(), deliver));
            *addr
        }
        AddressKind::Serial { port, baud } => {
            // The first open fails the bind: a wrong device is the user's.
            let (r, w) = open_serial(port, *baud)?;
            tokio::spawn(serial_loop(
                port.clone(),
                *baud,
                (r, w),
                current.clone(),
                deliver,
            ));
            SocketAddr::from(([0, 0, 0, 0], 0))
        }
        AddressKind::UdpIn(_) | AddressKind::UdpOut(_) => {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "not a stream endpoint",
            ))
        }
    };
    tokio::spawn(write_loop(out, current.clone(), clock));
    Ok((current.connected, addr))
}

fn open_serial(port: &str, baud: u32) -> io::Result<(Reader, Writer)> {
    use tokio_serial::SerialPortBuilderExt;
    let s = tokio_serial::new(port, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None)
        .open_native_async()
        .map_err(io::Error::from)?;
    let (r, w) = tokio::io::split(s);
    Ok((Box::new(r), Box::new(w)))
}

/// Writes each frame when due (vehicle time) to the current connection
/// (dropped while none is connected).
async fn write_loop(
    mut out: mpsc::UnboundedReceiver<Queued>,
    current: Current,
    mut clock: VehicleClock,
) {
    while let Some((due, bytes)) = out.recv().await {
        if !clock.until(due).await {
            return;
        }
        let mut w = current.writer.lock().await;
        if let Some(writer) = w.as_mut() {
            if let Err(e) = writer.write_all(&bytes).await {
                tracing::debug!("stream endpoint: write: {e}");
                *w = None;
                current.connected.store(false, Ordering::Relaxed);
            }
        }
    }
}

/// Makes `(reader, writer)` the current connection and reads frames from
/// it until it ends.
async fn serve(current: &Current, reader: Reader, writer: Writer, deliver: &Deliver) {
    let generation = current.generation.fetch_add(1, Ordering::Relaxed) + 1;
    *current.writer.lock().await = Some(writer);
    current.connected.store(true, Ordering::Relaxed);
    read_frames(reader, deliver).await;
    let mut w = current.writer.lock().await;
    if current.generation.load(Ordering::Relaxed) == generation {
        *w = None;
        current.connected.store(false, Ordering::Relaxed);
    }
}

/// Every CRC-valid frame of `reader` to `deliver`, until the stream ends
/// or the SITL stops listening.
async fn read_frames(reader: Reader, deliver: &Deliver) {
    let mut frames = mavlink::AsyncMavlinkReader::new(reader);
    loop {
        let r = tokio::select! {
            r = frames.read_any_raw_message::<Msg>() => r,
            _ = deliver.incoming.closed() => return,
        };
        match r {
            Ok(raw) => {
                // The frame's bytes go through the signing check.
                let bytes = match &raw {
                    mavlink::MAVLinkMessageRaw::V1(r) => r.raw_bytes(),
                    mavlink::MAVLinkMessageRaw::V2(r) => r.raw_bytes(),
                };
                let msgs = deliver.decode(bytes);
                if !msgs.is_empty() {
                    deliver.push(msgs);
                }
            }
            Err(mavlink::error::MessageReadError::Io(e)) => {
                tracing::debug!("stream endpoint: {e}");
                return;
            }
            // A bad checksum or an unknown message: the reader moved on.
            Err(_) => continue,
        }
    }
}

async fn accept_loop(listener: TcpListener, current: Current, deliver: Deliver) {
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = deliver.incoming.closed() => return,
        };
        match accepted {
            Ok((socket, peer)) => {
                tracing::info!("tcpin: client {peer}");
                let _ = socket.set_nodelay(true);
                let (r, w) = socket.into_split();
                let (current, deliver) = (current.clone(), deliver.clone());
                tokio::spawn(async move {
                    serve(&current, Box::new(r), Box::new(w), &deliver).await;
                });
            }
            Err(e) => {
                tracing::debug!("tcpin: accept: {e}");
                tokio::time::sleep(RETRY).await;
            }
        }
    }
}

async fn connect_loop(addr: SocketAddr, current: Current, deliver: Deliver) {
    while !deliver.closed() {
        match TcpStream::connect(addr).await {
            Ok(socket) => {
                tracing::info!("tcpout: connected to {addr}");
                let _ = socket.set_nodelay(true);
                let (r, w) = socket.into_split();
                serve(&current, Box::new(r), Box::new(w), &deliver).await;
            }
            Err(e) => tracing::trace!("tcpout {addr}: {e}"),
        }
        tokio::time::sleep(RETRY).await;
    }
}

async fn serial_loop(
    port: String,
    baud: u32,
    first: (Reader, Writer),
    current: Current,
    deliver: Deliver,
) {
    let mut next = Some(first);
    while !deliver.closed() {
        match next.take().map_or_else(|| open_serial(&port, baud), Ok) {
            Ok((r, w)) => serve(&current, r, w, &deliver).await,
            Err(e) => tracing::debug!("serial {port}: {e}"),
        }
        tokio::time::sleep(RETRY).await;
    }
}
