//! The byte transports under the MAVLink backend (TCP, UDP, serial through tokio-serial), split
//! into a reading and a writing half so one task can send while another waits for input
//! (mavlink.md §14), and the tlog both halves record into.

use std::io::{self, Write};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

use tokio::io::{AsyncReadExt, AsyncWriteExt, ReadHalf, WriteHalf};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio_serial::SerialStream;
use tracing::warn;

use super::address::Address;

/// The receiving half.
pub enum LinkReader {
    /// A TCP stream.
    Tcp(OwnedReadHalf),
    /// A UDP socket; the sender of the newest datagram becomes the peer (udpin).
    Udp(Arc<UdpSocket>, Arc<Mutex<Option<SocketAddr>>>),
    /// A serial port.
    Serial(ReadHalf<SerialStream>),
}

/// The sending half.
pub enum LinkWriter {
    /// A TCP stream.
    Tcp(OwnedWriteHalf),
    /// A UDP socket and its peer, once known.
    Udp(Arc<UdpSocket>, Arc<Mutex<Option<SocketAddr>>>),
    /// A serial port.
    Serial(WriteHalf<SerialStream>),
}

/// Opens `address`. A `tcpin:` address waits here for the autopilot to connect.
///
/// # Errors
/// When the address cannot be bound, reached or opened; the message names it.
pub async fn open(address: &Address) -> io::Result<(LinkReader, LinkWriter)> {
    let named = |e: io::Error| io::Error::new(e.kind(), format!("{address}: {e}"));
    match address {
        Address::TcpOut { host, port } => {
            let stream = TcpStream::connect((host.as_str(), *port))
                .await
                .map_err(named)?;
            stream.set_nodelay(true).map_err(named)?;
            let (r, w) = stream.into_split();
            Ok((LinkReader::Tcp(r), LinkWriter::Tcp(w)))
        }
        Address::TcpIn(at) => {
            let listener = TcpListener::bind(at).await.map_err(named)?;
            let (stream, _) = listener.accept().await.map_err(named)?;
            stream.set_nodelay(true).map_err(named)?;
            let (r, w) = stream.into_split();
            Ok((LinkReader::Tcp(r), LinkWriter::Tcp(w)))
        }
        Address::UdpIn(at) => {
            let socket = Arc::new(UdpSocket::bind(at).await.map_err(named)?);
            let peer = Arc::new(Mutex::new(None));
            Ok((
                LinkReader::Udp(socket.clone(), peer.clone()),
                LinkWriter::Udp(socket, peer),
            ))
        }
        Address::UdpOut { host, port } => {
            let socket = UdpSocket::bind("0.0.0.0:0").await.map_err(named)?;
            let mut targets = tokio::net::lookup_host((host.as_str(), *port))
                .await
                .map_err(named)?;
            let target = targets.next().ok_or_else(|| {
                named(io::Error::new(
                    io::ErrorKind::NotFound,
                    "no address for host",
                ))
            })?;
            let socket = Arc::new(socket);
            let peer = Arc::new(Mutex::new(Some(target)));
            Ok((
                LinkReader::Udp(socket.clone(), peer.clone()),
                LinkWriter::Udp(socket, peer),
            ))
        }
        Address::Serial { device, baud } => {
            let port = tokio_serial::SerialStream::open(&tokio_serial::new(device, *baud))
                .map_err(|e| named(io::Error::other(e)))?;
            let (r, w) = tokio::io::split(port);
            Ok((LinkReader::Serial(r), LinkWriter::Serial(w)))
        }
    }
}

impl LinkReader {
    /// Reads what has arrived into `buf`.
    ///
    /// # Errors
    /// When the link fails or closes (end of stream is an error: the autopilot is gone).
    pub async fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = match self {
            LinkReader::Tcp(r) => r.read(buf).await?,
            LinkReader::Serial(r) => r.read(buf).await?,
            LinkReader::Udp(socket, peer) => {
                let (n, from) = socket.recv_from(buf).await?;
                let mut peer = peer.lock().unwrap_or_else(|p| p.into_inner());
                if peer.is_none_or(|p| p != from) {
                    *peer = Some(from);
                }
                n
            }
        };
        if n == 0 && !matches!(self, LinkReader::Udp(..)) {
            return Err(io::Error::new(
                io::ErrorKind::UnexpectedEof,
                "the autopilot closed the link",
            ));
        }
        Ok(n)
    }
}

impl LinkWriter {
    /// Sends one frame. `Ok(false)`: not sent, because a udpin link has heard no peer yet
    /// (mavlink.md §14 pitfall 3).
    ///
    /// # Errors
    /// When the link fails.
    pub async fn write(&mut self, frame: &[u8]) -> io::Result<bool> {
        match self {
            LinkWriter::Tcp(w) => w.write_all(frame).await.map(|()| true),
            LinkWriter::Serial(w) => w.write_all(frame).await.map(|()| true),
            LinkWriter::Udp(socket, peer) => {
                let to = *peer.lock().unwrap_or_else(|p| p.into_inner());
                match to {
                    Some(to) => socket.send_to(frame, to).await.map(|_| true),
                    None => Ok(false),
                }
            }
        }
    }
}

/// A telemetry log in the format MAVProxy and QGroundControl write: each frame as it crossed
/// the link, in either direction, after its wall-clock time (microseconds since the Unix epoch,
/// big-endian u64). pymavlink and MAVExplorer read it.
#[derive(Clone)]
pub struct Tlog {
    inner: Arc<Mutex<TlogFile>>,
}

struct TlogFile {
    out: Option<io::BufWriter<std::fs::File>>,
    path: String,
    flushed: std::time::Instant,
}

/// The log is written out this often, so a run killed without warning loses at most this much.
const TLOG_FLUSH: std::time::Duration = std::time::Duration::from_millis(500);

impl Tlog {
    /// Creates (or truncates) the file.
    ///
    /// # Errors
    /// When it cannot be created.
    pub fn create(path: &Path) -> io::Result<Tlog> {
        let file = std::fs::File::create(path)
            .map_err(|e| io::Error::new(e.kind(), format!("--tlog {}: {e}", path.display())))?;
        Ok(Tlog {
            inner: Arc::new(Mutex::new(TlogFile {
                out: Some(io::BufWriter::new(file)),
                path: path.display().to_string(),
                flushed: std::time::Instant::now(),
            })),
        })
    }

    /// Records one frame. A write failure (a full disk) stops the log with a warning; it never
    /// stops the flight.
    pub fn record(&self, frame: &[u8]) {
        let mut guard = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let f = &mut *guard;
        let micros = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let due = f.flushed.elapsed() >= TLOG_FLUSH;
        let Some(out) = f.out.as_mut() else { return };
        let written = out
            .write_all(&micros.to_be_bytes())
            .and_then(|()| out.write_all(frame))
            .and_then(|()| if due { out.flush() } else { Ok(()) });
        if due {
            f.flushed = std::time::Instant::now();
        }
        if let Err(e) = written {
            warn!(path = %f.path, error = %e, "tlog write failed: the log stops here");
            f.out = None;
        }
    }

    /// Writes out what is buffered.
    pub fn flush(&self) {
        let mut f = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(out) = f.out.as_mut() {
            if let Err(e) = out.flush() {
                warn!(path = %f.path, error = %e, "tlog flush failed");
            }
        }
    }
}
