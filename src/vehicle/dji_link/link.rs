//! The state shared by the link's threads and the runner's side (dji-app-link.md §6): the one
//! session, the runner's newest command, the newest frame, the lines waiting to go out, and the
//! flight as the board knows it.

use std::collections::VecDeque;
use std::net::{IpAddr, Shutdown, TcpStream};
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Instant;

use super::config::DjiLinkConfig;
use super::flight::Flight;
use crate::clock::MonotonicClock;
use crate::types::{Command, Frame};
use crate::vehicle::VehicleEvent;

/// One accepted connection, told apart from its successors by `id`.
#[derive(Debug, Clone)]
pub struct Conn {
    /// Unique per accepted connection.
    pub id: u64,
    /// Who connected.
    pub peer: IpAddr,
    /// The socket (shared with its reader or writer).
    pub stream: Arc<TcpStream>,
}

impl Conn {
    /// Closes both directions; the reader blocked on it wakes with an error or end of stream.
    pub fn close(&self) {
        let _ = self.stream.shutdown(Shutdown::Both);
    }
}

/// Counters a user and the tests read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Sessions opened (a pair of connections from one phone).
    pub sessions: u64,
    /// Connections refused because another phone held the session.
    pub refused: u64,
    /// Frames that were not what the app sends (the connection was reset each time).
    pub invalid_frames: u64,
    /// Images received and decoded.
    pub images: u64,
    /// Lines written.
    pub lines: u64,
    /// Neutral lines written.
    pub neutral_lines: u64,
}

/// Everything behind the link's one lock.
#[derive(Debug, Default)]
pub struct LinkState {
    /// The image/event connection (app to board).
    pub image: Option<Conn>,
    /// The command connection (board to app).
    pub command: Option<Conn>,
    /// A session opened and its first line (neutral, §1 R5) is still to go.
    pub fresh_session: bool,
    /// When the last session ended (or the link started), while there is none.
    pub no_session_since: Option<Instant>,
    /// The runner's newest command and when it came.
    pub command_in: Option<(Command, Instant)>,
    /// The runner flies on its commands (false after `stop()` and the commit).
    pub flying_on_commands: bool,
    /// When the newest image arrived.
    pub last_image: Option<Instant>,
    /// Whole lines (mode words, toasts, a neutral line first) to send before the next command.
    pub queue: VecDeque<String>,
    /// The newest decoded frame: latest wins.
    pub newest_frame: Option<Frame>,
    /// The flight.
    pub flight: Flight,
    /// Events for the runner's next poll.
    pub events: Vec<VehicleEvent>,
    /// Counters.
    pub counters: LinkCounters,
    /// The board is shutting down: threads end.
    pub shutdown: bool,
    /// Ids for connections.
    pub next_id: u64,
}

impl LinkState {
    /// True while both connections are open.
    pub fn in_session(&self) -> bool {
        self.image.is_some() && self.command.is_some()
    }

    /// Ends the session: both sockets closed (the app reconnects both together, §1.1).
    pub fn end_session(&mut self, why: &str) {
        let had = self.in_session();
        for c in [self.image.take(), self.command.take()]
            .into_iter()
            .flatten()
        {
            c.close();
        }
        if had {
            tracing::warn!(
                why,
                "phone session ended: the app keeps repeating its last command until it reconnects"
            );
        }
        self.fresh_session = false;
        self.no_session_since.get_or_insert_with(Instant::now);
    }
}

/// The link: its state, the frame signal, the settings and the run clock.
#[derive(Debug)]
pub struct Link {
    /// The state.
    pub state: Mutex<LinkState>,
    /// Signalled when a frame arrives or the link shuts down.
    pub frame_ready: Condvar,
    /// The settings.
    pub config: DjiLinkConfig,
    /// The run clock (frames are stamped on it).
    pub clock: MonotonicClock,
    /// Where received images are also written, if anywhere.
    pub save_frames: Option<PathBuf>,
}

impl Link {
    /// A link with no session yet.
    pub fn new(
        config: DjiLinkConfig,
        clock: MonotonicClock,
        save_frames: Option<PathBuf>,
    ) -> Arc<Link> {
        Arc::new(Link {
            state: Mutex::new(LinkState {
                no_session_since: Some(Instant::now()),
                ..LinkState::default()
            }),
            frame_ready: Condvar::new(),
            config,
            clock,
            save_frames,
        })
    }

    /// The state, even after a thread panicked holding it (the data stays consistent: every
    /// update is a few assignments).
    pub fn lock(&self) -> MutexGuard<'_, LinkState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}
