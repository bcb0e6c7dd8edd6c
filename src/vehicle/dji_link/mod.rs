//! `--backend dji`: the board side of the author's Android app link, dialect T, the one the
//! paper flew (dji-app-link.md). The phone connects to us on two TCP ports: frames (WebP images
//! and event words) come in on one, command lines go out on the other. The app has no safety
//! logic and no telemetry: it repeats the last line forever, so every rule that stops motion
//! lives here (a 10 Hz sender on its own timer with a stale-command and stale-image watchdog,
//! neutral lines on every session start, stop, commit and exit), and height and heading are
//! dead-reckoned from what we sent ([`flight`]).

pub mod config;
pub mod flight;
pub mod frames;
pub mod lines;
mod link;
mod server;

use std::net::{IpAddr, SocketAddr, TcpListener};
use std::path::PathBuf;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{info, warn};

pub use link::LinkCounters;

use self::config::DjiLinkConfig;
use self::link::Link;
use super::{Inbox, Vehicle, VehicleError, VehicleEvent};
use crate::camera::{CameraError, CameraModel, FramePoll, FrameSource};
use crate::clock::{Clock, MonotonicClock};
use crate::types::{Command, FlightStatus, Frame, Timestamp, VehicleState};

/// What the link listens on.
#[derive(Debug, Clone, PartialEq)]
pub struct DjiLinkOptions {
    /// The address to bind both ports on (0.0.0.0 for a phone on the LAN).
    pub listen: IpAddr,
    /// Ports, caps and timings.
    pub config: DjiLinkConfig,
    /// Every received image is also written here as the app sent it (for calibration).
    pub save_frames: Option<PathBuf>,
}

/// The running link: its threads, shared by the vehicle and the frame source.
struct Running {
    link: Arc<Link>,
    threads: Vec<JoinHandle<()>>,
    ports: (u16, u16),
}

impl Drop for Running {
    fn drop(&mut self) {
        shutdown(&self.link);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Binds both ports and starts the link's threads; returns at once (no phone needed yet).
///
/// # Errors
/// A port that cannot be bound, named.
pub fn start(
    options: &DjiLinkOptions,
    camera: CameraModel,
    clock: MonotonicClock,
) -> Result<(DjiLinkVehicle, DjiFrames), String> {
    let cfg = options.config;
    let bind = |port: u16, what: &str| {
        TcpListener::bind(SocketAddr::new(options.listen, port)).map_err(|e| {
            format!(
                "cannot listen for the app's {what} on {}:{port}: {e}",
                options.listen
            )
        })
    };
    let image = bind(cfg.image_port, "images")?;
    let command = bind(cfg.command_port, "commands")?;
    let port = |l: &TcpListener| l.local_addr().map(|a| a.port()).unwrap_or(0);
    let ports = (port(&image), port(&command));
    if let Some(dir) = &options.save_frames {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("--save-frames: cannot create {}: {e}", dir.display()))?;
    }
    let link = Link::new(cfg, clock, options.save_frames.clone());
    let threads = vec![
        server::spawn_acceptor(link.clone(), image, command),
        server::spawn_sender(link.clone()),
    ];
    info!(listen = %options.listen, image_port = ports.0, command_port = ports.1, "waiting for the DJI app");
    let running = Arc::new(Running {
        link: link.clone(),
        threads,
        ports,
    });
    let name = format!("dji {}:{}/{}", options.listen, ports.0, ports.1);
    Ok((
        DjiLinkVehicle {
            running: running.clone(),
            name,
            committed: false,
        },
        DjiFrames { running, camera },
    ))
}

/// Neutral lines three times, 100 ms apart, then every thread ends and both sockets close
/// (dji-app-link.md §4.4).
fn shutdown(link: &Link) {
    neutral_three_times(link);
    let mut s = link.lock();
    s.shutdown = true;
    s.end_session("the board is shutting down");
    link.frame_ready.notify_all();
}

/// Makes the sender send only neutral lines and waits until three more have gone out (about
/// 0.3 s), or 1 s when the phone does not take them.
fn neutral_three_times(link: &Link) {
    let target = {
        let mut s = link.lock();
        s.flying_on_commands = false;
        s.command_in = Some((Command::NEUTRAL, Instant::now()));
        if !s.in_session() {
            return;
        }
        s.counters.neutral_lines + 3
    };
    let end = Instant::now() + Duration::from_secs(1);
    while Instant::now() < end {
        let s = link.lock();
        if s.counters.neutral_lines >= target || !s.in_session() {
            return;
        }
        drop(s);
        std::thread::sleep(Duration::from_millis(10));
    }
    warn!("the phone did not take three neutral lines within 1 s");
}

/// The vehicle side of the link.
pub struct DjiLinkVehicle {
    running: Arc<Running>,
    name: String,
    committed: bool,
}

impl DjiLinkVehicle {
    /// The bound (image, command) ports; useful when the settings asked for port 0.
    pub fn ports(&self) -> (u16, u16) {
        self.running.ports
    }

    /// The link's counters.
    pub fn counters(&self) -> LinkCounters {
        self.running.link.lock().counters
    }

    /// Waits until the phone has opened a session, up to `within`.
    ///
    /// # Errors
    /// When no phone came.
    pub fn wait_for_phone(&self, within: Duration) -> Result<(), String> {
        let end = Instant::now() + within;
        let mut told = Instant::now();
        loop {
            if self.running.link.lock().in_session() {
                return Ok(());
            }
            if Instant::now() >= end {
                return Err(format!(
                    "no phone connected within {:.0} s: in the app, enter this computer's address and keep the app open",
                    within.as_secs_f64()
                ));
            }
            if told.elapsed() > Duration::from_secs(10) {
                info!("still waiting for the DJI app to connect");
                told = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Vehicle for DjiLinkVehicle {
    fn name(&self) -> &str {
        &self.name
    }

    fn poll(&mut self, inbox: &mut Inbox) -> Result<(), VehicleError> {
        let link = &self.running.link;
        let mut s = link.lock();
        inbox.events.append(&mut s.events);
        let airborne = matches!(
            s.flight.status,
            FlightStatus::Flying | FlightStatus::Landing
        );
        let gone_for = s.no_session_since.map(|t| t.elapsed().as_secs_f64());
        if airborne && gone_for.is_some_and(|g| g > link.config.link_lost_s) {
            inbox.events.push(VehicleEvent::LinkLost {
                reason: format!(
                    "the phone has been gone for {:.1} s (the app repeats the last command it had: turn virtual sticks off)",
                    link.config.link_lost_s
                ),
            });
        }
        let f = &s.flight;
        inbox.states.push(VehicleState {
            time: link.clock.now(),
            status: f.status,
            height_m: f.height_m,
            velocity_enu_mps: f.velocity_enu(),
            heading_rad: f.heading_rad,
            // Nothing on the wire reports the gimbal or the attitude (§5 G8): the controller's
            // image-based gimbal servo and the level-pad assumption need neither.
            gimbal_tilt_rad: None,
            level_from_cam: None,
        });
        Ok(())
    }

    fn send(&mut self, cmd: &Command) -> Result<(), VehicleError> {
        if !cmd.is_finite() {
            return Err(VehicleError::InvalidCommand(*cmd));
        }
        let mut s = self.running.link.lock();
        if !s.flight.committed {
            s.command_in = Some((*cmd, Instant::now()));
            s.flying_on_commands = s.flight.status == FlightStatus::Flying;
        }
        Ok(())
    }

    fn takeoff(&mut self, height_m: f64) -> Result<(), VehicleError> {
        // Takeoff is the operator's button (§5 G10): wait for the word.
        let dji = self.running.link.config.takeoff_height_m;
        if (height_m - dji).abs() > 0.05 {
            warn!(
                asked = height_m,
                dji, "DJI takes off to its own height, not the profile's"
            );
        }
        let mut s = self.running.link.lock();
        s.queue.extend(lines::toast("ready: press Takeoff"));
        info!("waiting for the operator to press Takeoff in the app");
        Ok(())
    }

    fn commit_landing(&mut self) -> Result<(), VehicleError> {
        if std::mem::replace(&mut self.committed, true) {
            return Ok(());
        }
        let mut s = self.running.link.lock();
        s.flight.committed = true;
        s.flying_on_commands = false;
        s.command_in = Some((Command::NEUTRAL, Instant::now()));
        // Hold first, then the word; neutral lines keep the link alive until `landed` (§3.3).
        s.queue.push_back(lines::NEUTRAL.to_string());
        s.queue.push_back("landing\n".to_string());
        warn!("landing word sent: if virtual sticks are off, the app lands whenever they are next turned on (§5 G3)");
        Ok(())
    }

    fn stop(&mut self) -> Result<(), VehicleError> {
        neutral_three_times(&self.running.link);
        Ok(())
    }
}

/// The frames from the app, decoded on the link's reader thread; the newest wins.
pub struct DjiFrames {
    running: Arc<Running>,
    camera: CameraModel,
}

impl FrameSource for DjiFrames {
    fn camera(&self) -> &CameraModel {
        &self.camera
    }

    fn next_frame(&mut self, deadline: Timestamp) -> Result<FramePoll, CameraError> {
        let link = &self.running.link;
        let mut s = link.lock();
        loop {
            if let Some(frame) = s.newest_frame.take() {
                return check_size(frame, &self.camera);
            }
            if s.shutdown {
                return Ok(FramePoll::Ended);
            }
            let wait = link.clock.until(deadline);
            if wait.is_zero() {
                return Ok(FramePoll::NotYet);
            }
            s = link
                .frame_ready
                .wait_timeout(s, wait)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

/// The calibration must be of the images as received (§2.3): another size is refused.
fn check_size(frame: Frame, camera: &CameraModel) -> Result<FramePoll, CameraError> {
    let (w, h) = frame.image.dimensions();
    if (w, h) != (camera.width, camera.height) {
        // Every frame will be so: a wrong calibration, not a bad frame.
        return Err(CameraError::Open {
            source_name: "the DJI app's frames".into(),
            reason: format!(
                "the app sent {w}x{h} images but the calibration is for {}x{}: calibrate on the images as received",
                camera.width, camera.height
            ),
        });
    }
    Ok(FramePoll::Frame(frame))
}

#[cfg(test)]
mod tests;
