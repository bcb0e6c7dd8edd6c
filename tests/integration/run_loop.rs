//! The loop for real vehicles (issue 7), over the simulator: ticks without frames, stale inputs,
//! vehicle events, and a neutral last command on every way out.
//!
//! The wrappers below are test doubles of what a real backend can do (stall, end, fail, report
//! an event); the frames, the detector, the controller and the drone are the real ones. Every
//! time is simulated time, so nothing here depends on the machine's speed.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::{AtomicUsize, Ordering};

use fiducial_lander::camera::{CameraError, CameraModel, FramePoll, FrameSource};
use fiducial_lander::clock::Clock;
use fiducial_lander::control::phase::Phase;
use fiducial_lander::fiducial::{self, Detector, Kind, MarkerObservation};
use fiducial_lander::record::FrameRecord;
use fiducial_lander::runner::{
    self, Hooks, LoopError, Parts, RunConfig, RunOutcome, StaleError, StopReason,
};
use fiducial_lander::sim::devices::Sim;
use fiducial_lander::sim::scenario::Scenario;
use fiducial_lander::types::{Command, Frame, Timestamp};
use fiducial_lander::vehicle::sim::SimVehicle;
use fiducial_lander::vehicle::{Inbox, Vehicle, VehicleError, VehicleEvent};

/// The bound: neutral motion within 0.5 s of the last frame (plus one 50 ms tick).
const NEUTRAL_WITHIN_S: f64 = 0.5 + 0.05;
/// When the short tests act: well into the search, while the drone spins on our commands.
const ACT_AT_S: f64 = 7.0;

/// What happens to the run, and when (simulated seconds).
#[derive(Clone, Default)]
struct Script {
    /// Frames are swallowed from the first approach tick + .0 for .1 seconds.
    stall_in_approach: Option<(f64, f64)>,
    source_ends_at: Option<f64>,
    source_fails_at: Option<f64>,
    detector_fails_at: Option<f64>,
    send_fails_at: Option<f64>,
    poll_fails_at: Option<f64>,
    telemetry_stops_at: Option<f64>,
    telemetry_backwards_at: Option<f64>,
    event_at: Option<(f64, VehicleEvent)>,
    signal_at: Option<f64>,
}

/// Everything the vehicle was told, in order, with the simulated time.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Told {
    Send(f64, Command),
    Stop(f64),
}

impl Told {
    fn is_neutral(&self) -> bool {
        match self {
            Told::Send(_, c) => c.is_neutral(),
            Told::Stop(_) => true,
        }
    }
    fn time(&self) -> f64 {
        match self {
            Told::Send(t, _) | Told::Stop(t) => *t,
        }
    }
}

struct Shared {
    sim: Sim,
    script: Script,
    told: Vec<Told>,
    stall: Option<(f64, f64)>,
    last_frame_s: Option<f64>,
}

type Handle = Rc<RefCell<Shared>>;

fn now_s(h: &Handle) -> f64 {
    h.borrow().sim.now().as_secs_f64()
}

fn due(at: Option<f64>, now: f64) -> bool {
    at.is_some_and(|t| now >= t)
}

struct ScriptedSource {
    inner: Box<dyn FrameSource>,
    h: Handle,
}

impl FrameSource for ScriptedSource {
    fn camera(&self) -> &CameraModel {
        self.inner.camera()
    }

    fn next_frame(&mut self, deadline: Timestamp) -> Result<FramePoll, CameraError> {
        let now = now_s(&self.h);
        let script = self.h.borrow().script.clone();
        if due(script.source_ends_at, now) {
            return Ok(FramePoll::Ended);
        }
        if due(script.source_fails_at, now) {
            return Err(CameraError::Io {
                source_name: "scripted camera".into(),
                source: std::io::Error::other("unplugged"),
            });
        }
        match self.inner.next_frame(deadline)? {
            FramePoll::Frame(f) => {
                let t = now_s(&self.h);
                let stalled = self.h.borrow().stall.is_some_and(|(a, b)| t >= a && t < b);
                if stalled {
                    self.inner.recycle(f);
                    return Ok(FramePoll::NotYet);
                }
                self.h.borrow_mut().last_frame_s = Some(t);
                Ok(FramePoll::Frame(f))
            }
            other => Ok(other),
        }
    }

    fn recycle(&mut self, frame: Frame) {
        self.inner.recycle(frame);
    }
}

struct ScriptedVehicle {
    inner: SimVehicle,
    h: Handle,
    event_sent: bool,
}

impl Vehicle for ScriptedVehicle {
    fn name(&self) -> &str {
        "scripted sim"
    }

    fn poll(&mut self, inbox: &mut Inbox) -> Result<(), VehicleError> {
        let now = now_s(&self.h);
        let script = self.h.borrow().script.clone();
        if due(script.poll_fails_at, now) {
            return Err(VehicleError::LinkLost {
                peer: "scripted".into(),
                reason: "serial port vanished".into(),
            });
        }
        let before = inbox.states.len();
        self.inner.poll(inbox)?;
        if due(script.telemetry_stops_at, now) {
            inbox.states.truncate(before);
        }
        if due(script.telemetry_backwards_at, now) {
            if let Some(mut s) = inbox.states.last().copied() {
                s.time = s.time - std::time::Duration::from_secs(1);
                inbox.states.push(s);
            }
        }
        if let Some((at, event)) = script.event_at {
            if now >= at && !self.event_sent {
                self.event_sent = true;
                inbox.events.push(event);
            }
        }
        Ok(())
    }

    fn send(&mut self, cmd: &Command) -> Result<(), VehicleError> {
        let now = now_s(&self.h);
        if due(self.h.borrow().script.send_fails_at, now) {
            return Err(VehicleError::LinkLost {
                peer: "scripted".into(),
                reason: "write failed".into(),
            });
        }
        self.h.borrow_mut().told.push(Told::Send(now, *cmd));
        self.inner.send(cmd)
    }

    fn takeoff(&mut self, height_m: f64) -> Result<(), VehicleError> {
        self.inner.takeoff(height_m)
    }

    fn commit_landing(&mut self) -> Result<(), VehicleError> {
        self.inner.commit_landing()
    }

    fn stop(&mut self) -> Result<(), VehicleError> {
        let now = now_s(&self.h);
        self.h.borrow_mut().told.push(Told::Stop(now));
        self.inner.stop()
    }
}

struct ScriptedDetector {
    inner: Box<dyn Detector>,
    fails_at: Option<f64>,
}

impl Detector for ScriptedDetector {
    fn kind(&self) -> Kind {
        self.inner.kind()
    }

    fn detect(
        &mut self,
        frame: &Frame,
        out: &mut Vec<MarkerObservation>,
    ) -> Result<(), fiducial::DetectError> {
        if due(self.fails_at, frame.capture_time.as_secs_f64()) {
            return Err(fiducial::DetectError::FrameSize {
                seq: frame.seq,
                got_w: 1,
                got_h: 1,
                want_w: frame.image.width(),
                want_h: frame.image.height(),
            });
        }
        self.inner.detect(frame, out)
    }
}

struct Flown {
    result: anyhow::Result<RunOutcome>,
    told: Vec<Told>,
    last_frame_s: Option<f64>,
    stall: Option<(f64, f64)>,
}

/// Flies the paper's default start (seed 1) under `script`.
fn fly(script: Script) -> Flown {
    let scenario = Scenario::paper(Kind::AprilTag48h12, 1);
    let sim = Sim::new(&scenario, CameraModel::spark()).expect("valid scenario");
    let markers = sim.markers();
    let h: Handle = Rc::new(RefCell::new(Shared {
        sim: sim.clone(),
        script: script.clone(),
        told: Vec::new(),
        stall: None,
        last_frame_s: None,
    }));
    let mut source = ScriptedSource {
        inner: Box::new(sim.frame_source()),
        h: h.clone(),
    };
    let mut vehicle = ScriptedVehicle {
        inner: SimVehicle::new(sim.clone()),
        h: h.clone(),
        event_sent: false,
    };
    let mut detector = ScriptedDetector {
        inner: fiducial::build(Kind::AprilTag48h12, source.camera(), &markers).expect("detector"),
        fails_at: script.detector_fails_at,
    };
    let interrupt = AtomicUsize::new(0);
    let mut progress = |r: &FrameRecord| {
        let mut s = h.borrow_mut();
        if let (Some((after, len)), None, Phase::Approach) =
            (s.script.stall_in_approach, s.stall, r.phase)
        {
            s.stall = Some((r.time_s + after, r.time_s + after + len));
        }
        if due(s.script.signal_at, r.time_s) {
            interrupt.store(15, Ordering::Relaxed);
        }
    };
    let result = runner::run(
        Parts {
            clock: &sim as &dyn Clock,
            source: &mut source,
            detector: &mut detector,
            vehicle: &mut vehicle,
            truth: Some(&sim),
        },
        &markers,
        &RunConfig::default(),
        Hooks {
            interrupt: Some(&interrupt),
            progress: &mut progress,
        },
    );
    let s = h.borrow();
    Flown {
        result,
        told: s.told.clone(),
        last_frame_s: s.last_frame_s,
        stall: s.stall,
    }
}

/// The run commanded motion, and the last thing the vehicle was told was neutral.
fn assert_ends_neutral(f: &Flown) {
    assert!(
        f.told.iter().any(|t| !t.is_neutral()),
        "the run never commanded motion"
    );
    let last = f.told.last().expect("the vehicle was told something");
    assert!(last.is_neutral(), "last command is not neutral: {last:?}");
}

fn stop_reason(f: &Flown) -> StopReason {
    match &f.result {
        Ok(o) => o.stop,
        Err(e) => panic!("the run failed: {e:#}"),
    }
}

fn error_text(f: &Flown) -> String {
    match &f.result {
        Ok(o) => panic!("the run should have failed, it stopped with {:?}", o.stop),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn a_stall_in_the_approach_sends_neutral_within_half_a_second_then_the_flight_goes_on() {
    let f = fly(Script {
        stall_in_approach: Some((2.0, 2.0)),
        ..Script::default()
    });
    let (from, to) = f
        .stall
        .expect("the approach was reached and the stall happened");
    // The last frame before the stall arrived at or before `from`.
    let last_before = f
        .told
        .iter()
        .rfind(|t| t.time() < from && !t.is_neutral())
        .map(Told::time)
        .expect("moving before the stall");
    let commands_in_stall: Vec<_> = f
        .told
        .iter()
        .filter(|t| t.time() >= from + NEUTRAL_WITHIN_S && t.time() < to)
        .collect();
    assert!(
        commands_in_stall.len() >= 20,
        "the loop keeps ticking through the stall: {} commands",
        commands_in_stall.len()
    );
    assert!(
        commands_in_stall.iter().all(|t| t.is_neutral()),
        "motion was commanded more than 0.5 s into the stall (last motion at {last_before})"
    );
    assert!(
        f.told
            .iter()
            .any(|t| t.time() >= from && t.time() < from + NEUTRAL_WITHIN_S && t.is_neutral()),
        "neutral went out within 0.5 s of the stall"
    );
    assert_eq!(stop_reason(&f), StopReason::Landed, "the flight went on");
    assert!(f.last_frame_s.is_some_and(|t| t > to));
    assert_ends_neutral(&f);
}

#[test]
fn landed_ends_neutral_and_the_same_seed_gives_the_same_records() {
    let a = fly(Script::default());
    assert_eq!(stop_reason(&a), StopReason::Landed);
    assert_ends_neutral(&a);
    let b = fly(Script::default());
    let strip = |f: &Flown| -> Vec<FrameRecord> {
        let mut r = f.result.as_ref().expect("landed").records.clone();
        r.iter_mut().for_each(|r| r.detect_ms = Default::default());
        r
    };
    let (ra, rb) = (strip(&a), strip(&b));
    assert!(ra.len() > 500, "ticks, not frames: {}", ra.len());
    assert_eq!(
        ra, rb,
        "ticks without frames keep the simulation deterministic"
    );
}

#[test]
fn stream_ended_ends_neutral() {
    let f = fly(Script {
        source_ends_at: Some(ACT_AT_S),
        ..Script::default()
    });
    assert_eq!(stop_reason(&f), StopReason::StreamEnded);
    assert_ends_neutral(&f);
}

#[test]
fn control_taken_away_stops_commanding_at_once() {
    let f = fly(Script {
        event_at: Some((
            ACT_AT_S,
            VehicleEvent::ControlTaken {
                by: "LOITER".into(),
            },
        )),
        ..Script::default()
    });
    assert_eq!(stop_reason(&f), StopReason::ControlTakenAway);
    let after: Vec<_> = f.told.iter().filter(|t| t.time() >= ACT_AT_S).collect();
    assert!(
        matches!(after.as_slice(), [Told::Stop(_)]),
        "after the pilot took over only the stop went out: {after:?}"
    );
    assert_ends_neutral(&f);
}

#[test]
fn a_signal_ends_neutral() {
    let f = fly(Script {
        signal_at: Some(ACT_AT_S),
        ..Script::default()
    });
    assert_eq!(stop_reason(&f), StopReason::Interrupted(15));
    assert_ends_neutral(&f);
}

#[test]
fn an_error_from_each_trait_ends_neutral() {
    let cases: [(&str, Script, &str); 4] = [
        (
            "camera",
            Script {
                source_fails_at: Some(ACT_AT_S),
                ..Script::default()
            },
            "unplugged",
        ),
        (
            "detector",
            Script {
                detector_fails_at: Some(ACT_AT_S),
                ..Script::default()
            },
            "the detector was built for",
        ),
        (
            "vehicle send",
            Script {
                send_fails_at: Some(ACT_AT_S),
                ..Script::default()
            },
            "write failed",
        ),
        (
            "vehicle poll",
            Script {
                poll_fails_at: Some(ACT_AT_S),
                ..Script::default()
            },
            "serial port vanished",
        ),
    ];
    for (what, script, says) in cases {
        let f = fly(script);
        let text = error_text(&f);
        assert!(text.contains(says), "{what}: {text}");
        assert_ends_neutral(&f);
    }
}

#[test]
fn telemetry_that_stops_holds_within_half_a_second_then_fails_clearly() {
    let f = fly(Script {
        telemetry_stops_at: Some(ACT_AT_S),
        ..Script::default()
    });
    let err = f.result.as_ref().expect_err("the run failed");
    assert!(
        matches!(
            err.downcast_ref::<LoopError>(),
            Some(LoopError::Stale(StaleError::Telemetry { .. }))
        ),
        "{err:#}"
    );
    assert!(format!("{err:#}").contains("no telemetry"), "{err:#}");
    // The last sample is up to one telemetry period older than the cut.
    let moving_after = f
        .told
        .iter()
        .filter(|t| !t.is_neutral())
        .map(Told::time)
        .fold(0.0, f64::max);
    assert!(
        moving_after < ACT_AT_S + NEUTRAL_WITHIN_S,
        "motion commanded at {moving_after} s with telemetry gone since {ACT_AT_S} s"
    );
    assert_ends_neutral(&f);
}

#[test]
fn telemetry_back_in_time_and_a_late_refusal_stop_with_clear_errors() {
    let back = fly(Script {
        telemetry_backwards_at: Some(ACT_AT_S),
        ..Script::default()
    });
    assert!(error_text(&back).contains("telemetry went back in time"));
    assert_ends_neutral(&back);

    let refused = fly(Script {
        event_at: Some((
            ACT_AT_S,
            VehicleEvent::Refused {
                what: "GUIDED mode",
                reason: "COMMAND_ACK denied".into(),
            },
        )),
        ..Script::default()
    });
    let err = refused.result.as_ref().expect_err("failed");
    assert!(
        matches!(
            err.downcast_ref::<VehicleError>(),
            Some(VehicleError::Refused { .. })
        ),
        "{err:#}"
    );
    assert!(format!("{err:#}").contains("refused GUIDED mode: COMMAND_ACK denied"));
    assert_ends_neutral(&refused);
}
