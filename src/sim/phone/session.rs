//! One session of the app: the image socket (port A, app → board) and the command socket (port
//! B, board → app), opened together and closed together (dji-app-link.md §1.1).
//!
//! The app spawns one reader thread per 50 ms tick; here one reader thread per session reads
//! lines into a queue that the tick drains one line at a time, which applies lines at the same
//! rate and in the same order, and sees the read timeout, the error or the end of stream only
//! after the lines that came before it, as the app does.

use std::io::{self, BufRead, BufReader, Write};
use std::net::{IpAddr, Shutdown, TcpStream};
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError};
use std::thread::JoinHandle;
use std::time::Duration;

/// The app's read timeout on both sockets (§1.1, the keep-alive rule of §3.4).
pub const READ_TIMEOUT: Duration = Duration::from_millis(1500);
/// A write to port A that blocks this long counts as failed. The app has none: it writes from a
/// thread of its own per frame, so a stuck write never stalls its timer; the double writes from
/// its one thread, and must not stall for ever.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// Lines read and not yet applied, at most; beyond it the reader waits and the lines queue in the
/// socket, as the app's do.
const LINE_QUEUE: usize = 1024;
/// A longer line is treated as a broken stream: the board never sends one, and the double's
/// memory stays bounded.
const MAX_LINE_BYTES: usize = 64 * 1024;

/// What the reader saw on port B.
#[derive(Debug, Clone, PartialEq)]
pub enum ReaderEvent {
    /// One line, without its terminator.
    Line(String),
    /// The read timed out, failed or reached the end of the stream: the app closes both.
    Closed(String),
}

/// Both sockets and the reader of port B.
pub struct Session {
    image: TcpStream,
    command: TcpStream,
    events: Option<Receiver<ReaderEvent>>,
    reader: Option<JoinHandle<()>>,
}

impl Session {
    /// Connects port A, then port B (blocking connects, as the app's), and starts the reader.
    ///
    /// # Errors
    /// When either connect or a socket option fails; whatever was opened is closed again.
    pub fn connect(board: IpAddr, image_port: u16, command_port: u16) -> io::Result<Session> {
        let image = TcpStream::connect((board, image_port))?;
        let command = TcpStream::connect((board, command_port))?;
        image.set_read_timeout(Some(READ_TIMEOUT))?;
        command.set_read_timeout(Some(READ_TIMEOUT))?;
        image.set_write_timeout(Some(WRITE_TIMEOUT))?;
        let stream = command.try_clone()?;
        let (tx, rx) = mpsc::sync_channel(LINE_QUEUE);
        let reader = std::thread::Builder::new()
            .name("phone-reader".into())
            .spawn(move || read_lines(BufReader::new(stream), tx))?;
        Ok(Session {
            image,
            command,
            events: Some(rx),
            reader: Some(reader),
        })
    }

    /// Sends one frame as the app does: the 4-byte big-endian length, then the payload, as two
    /// separate writes (§2.1).
    ///
    /// # Errors
    /// When a write fails or times out; the caller then closes the session.
    pub fn write_frame(&mut self, payload: &[u8]) -> io::Result<()> {
        self.write_prefix(payload.len())?;
        self.image.write_all(payload)
    }

    /// The fault of a phone that vanishes mid-frame: the prefix, then only the first half of the
    /// payload.
    ///
    /// # Errors
    /// When a write fails.
    pub fn write_half_frame(&mut self, payload: &[u8]) -> io::Result<()> {
        self.write_prefix(payload.len())?;
        self.image.write_all(&payload[..payload.len() / 2])
    }

    fn write_prefix(&mut self, len: usize) -> io::Result<()> {
        let n = u32::try_from(len)
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "frame longer than 4 GiB"))?;
        self.image.write_all(&n.to_be_bytes())
    }

    /// The oldest event the reader queued, if any; a reader gone without a word counts as closed.
    pub fn next_event(&self) -> Option<ReaderEvent> {
        match self.events.as_ref()?.try_recv() {
            Ok(event) => Some(event),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(ReaderEvent::Closed("reader gone".into())),
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        // Shutting down wakes the blocked reader; dropping the queue frees one waiting to send.
        let _ = self.image.shutdown(Shutdown::Both);
        let _ = self.command.shutdown(Shutdown::Both);
        self.events.take();
        if let Some(reader) = self.reader.take() {
            let _ = reader.join();
        }
    }
}

/// Reads lines until the stream breaks, then reports why and ends.
fn read_lines(mut stream: BufReader<TcpStream>, tx: SyncSender<ReaderEvent>) {
    let mut pending_lf = false;
    loop {
        let event = match read_line(&mut stream, &mut pending_lf) {
            Ok(Some(line)) => ReaderEvent::Line(line),
            Ok(None) => ReaderEvent::Closed("end of stream".into()),
            Err(e) if is_timeout(&e) => ReaderEvent::Closed("read timeout (1.5 s)".into()),
            Err(e) => ReaderEvent::Closed(format!("read failed: {e}")),
        };
        let last = matches!(event, ReaderEvent::Closed(_));
        if tx.send(event).is_err() || last {
            return;
        }
    }
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

/// One line as Java's `readLine` reads it: ended by `\n`, `\r\n` or a lone `\r`; at the end of
/// the stream a partial line is returned, and `None` when there is nothing. `pending_lf` carries
/// a `\r` seen at the end of the previous line, so the `\n` of a split `\r\n` is skipped.
fn read_line(r: &mut impl BufRead, pending_lf: &mut bool) -> io::Result<Option<String>> {
    let mut line = Vec::new();
    loop {
        let buf = r.fill_buf()?;
        let Some(&byte) = buf.first() else {
            return Ok((!line.is_empty()).then(|| text(line)));
        };
        r.consume(1);
        let skip = std::mem::take(pending_lf);
        match byte {
            b'\n' if skip => {}
            b'\n' => return Ok(Some(text(line))),
            b'\r' => {
                *pending_lf = true;
                return Ok(Some(text(line)));
            }
            _ if line.len() >= MAX_LINE_BYTES => {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidData,
                    "line longer than 64 KiB",
                ));
            }
            _ => line.push(byte),
        }
    }
}

/// The board sends ASCII; anything else is kept, replaced, so it still shows in the log.
fn text(bytes: Vec<u8>) -> String {
    String::from_utf8(bytes).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(input: &[u8]) -> Vec<String> {
        let mut r = io::Cursor::new(input.to_vec());
        let mut pending = false;
        let mut out = Vec::new();
        while let Some(l) = read_line(&mut r, &mut pending).expect("in memory") {
            out.push(l);
        }
        out
    }

    #[test]
    fn reads_lines_like_java_read_line() {
        assert_eq!(lines(b"a\nb\r\nc\rd\n\ne"), ["a", "b", "c", "d", "", "e"]);
    }
}
