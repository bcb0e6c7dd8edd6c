//! Run metrics computed from the per-tick records (method.md §5): pure functions, no I/O.
//!
//! Owns the definitions of the run's metrics: wrong-candidate rate, orientation-discontinuity
//! rate, detection time and rate, latency, gated rate, and the time in each phase and the number
//! of searches (these two are defined here only; the report takes them from [`RunSummary`]).
//! Frame metrics are taken over the records that carry a frame; phase times over all ticks. It
//! refuses what the records cannot show: pad losses are counted by the controller, and whether
//! the drone landed on the pad (and the touchdown error) is decided by the experiment from the
//! simulator's geometry.
//!
//! The design decision a reader would question: `detect_hz` is `1000 / mean(detect_ms)`, the
//! rate the detector alone sustains on this machine, not frames per second of the run. The
//! paper's detection rate measures the detector, and a run's frame rate is set by the camera and
//! the link; that one is reported separately as `frame_rate_hz`.

use serde::ser::{Serialize, SerializeMap, Serializer};

use super::{phase_spans, FrameRecord};
use crate::control::phase::Phase;

/// The arithmetic mean of the non-NaN values, or `None` when there are none.
pub fn mean(values: &[f64]) -> Option<f64> {
    let (sum, n) = values
        .iter()
        .filter(|x| !x.is_nan())
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The sample standard deviation (divisor n - 1) of the non-NaN values, or `None` with fewer
/// than two.
pub fn std_dev(values: &[f64]) -> Option<f64> {
    let m = mean(values)?;
    let (ss, n) = values
        .iter()
        .filter(|x| !x.is_nan())
        .fold((0.0, 0usize), |(s, n), x| (s + (x - m) * (x - m), n + 1));
    (n > 1).then(|| (ss / (n - 1) as f64).sqrt())
}

/// The median of the non-NaN values (the mean of the middle two for an even count), or `None`
/// when there are none.
pub fn median(values: &[f64]) -> Option<f64> {
    percentile(values, 50.0)
}

/// The `p`-th percentile (`p` in [0, 100]) of the non-NaN values, interpolating linearly between
/// the closest order statistics (rank `p / 100 * (n - 1)`, the common "linear" definition).
/// `None` when there are no values or `p` is outside [0, 100].
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    if !(0.0..=100.0).contains(&p) {
        return None;
    }
    let mut sorted: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_unstable_by(f64::total_cmp);
    let rank = p / 100.0 * (sorted.len() - 1) as f64;
    let lo = rank.floor() as usize;
    let hi = rank.ceil() as usize;
    let frac = rank - lo as f64;
    if lo == hi {
        Some(sorted[lo])
    } else {
        Some(sorted[lo] + (sorted[hi] - sorted[lo]) * frac)
    }
}

/// Seconds spent in each phase, in the order of [`Phase::ALL`]; only phases that were entered
/// appear. Serialises as a JSON object keyed by phase name, in that order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PhaseDurations {
    entries: Vec<(Phase, f64)>,
}

impl PhaseDurations {
    /// Seconds in `phase` (summed over every visit), or `None` when it was never entered.
    pub fn get(&self, phase: Phase) -> Option<f64> {
        self.entries
            .iter()
            .find(|(p, _)| *p == phase)
            .map(|(_, s)| *s)
    }

    /// `(phase, seconds)` pairs in phase order.
    pub fn iter(&self) -> impl Iterator<Item = (Phase, f64)> + '_ {
        self.entries.iter().copied()
    }

    /// Number of phases entered.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when no phase was entered (no records).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

impl Serialize for PhaseDurations {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.entries.len()))?;
        for (p, s) in &self.entries {
            map.serialize_entry(p.name(), s)?;
        }
        map.end()
    }
}

/// What one run's records say about it (method.md §5, the per-frame part).
///
/// Rates are `None` when their denominator is zero (for example no detection with simulator
/// truth), never a made-up 0.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct RunSummary {
    /// Control ticks (all records).
    pub ticks: usize,
    /// Frames processed (records with a frame).
    pub frames: usize,
    /// Frames in which the pad was detected.
    pub detections: usize,
    /// Time from the first record to the last (s).
    pub duration_s: f64,
    /// Processed frames per second: `(frames - 1)` over the time from the first record with a
    /// frame to the last.
    pub frame_rate_hz: Option<f64>,
    /// Detections whose chosen candidate could be judged against the truth (simulator only).
    pub judged_candidates: usize,
    /// Of `judged_candidates`, the fraction whose chosen candidate was wrong.
    pub wrong_candidate_rate: Option<f64>,
    /// Detections that had a previous detection to compare the pad normal with (the records with
    /// `normal_jump` set).
    pub detection_pairs: usize,
    /// Of `detection_pairs`, the fraction whose pad normal jumped by more than 20 deg: the
    /// paper's orientation-discontinuity rate (compared in the level frame where the camera
    /// attitude is reported, `record::build`).
    pub discontinuity_rate: Option<f64>,
    /// Median detection wall time over the processed frames (ms).
    pub detect_ms_median: Option<f64>,
    /// 95th percentile of the detection wall time over the processed frames (ms): the
    /// full-frame searches of a region-of-interest detector show here, not in the median.
    pub detect_ms_p95: Option<f64>,
    /// `1000 / mean(detect_ms)` over the processed frames: the detector's own rate (Hz).
    pub detect_hz: Option<f64>,
    /// Median capture-to-command latency over the processed frames (s).
    pub latency_s_median: Option<f64>,
    /// 95th percentile of the capture-to-command latency over the processed frames (s).
    pub latency_s_p95: Option<f64>,
    /// Detections the pad filter judged against its estimate or started from (the records with
    /// `gated` set).
    pub observations: usize,
    /// Of `observations`, the fraction the filter's gate rejected.
    pub gated_rate: Option<f64>,
    /// How many times the search phase was entered.
    pub searches: usize,
    /// Time in each phase: from the first record of a visit to the first record of the next
    /// phase (the last visit ends at the last record), summed over visits.
    pub phase_durations_s: PhaseDurations,
}

impl RunSummary {
    /// Summarises `records`, taken in the order given (the order they were written).
    pub fn from_records(records: &[FrameRecord]) -> RunSummary {
        let with_frame = || records.iter().filter(|r| r.frame_seq.is_some());
        let frames = with_frame().count();
        let detected = || with_frame().filter(|r| r.detected);
        let detections = detected().count();
        let span_s = |first: Option<&FrameRecord>, last: Option<&FrameRecord>| {
            first.zip(last).map_or(0.0, |(a, b)| b.time_s - a.time_s)
        };
        let duration_s = span_s(records.first(), records.last());
        let frames_s = span_s(with_frame().next(), with_frame().next_back());
        let frame_rate_hz = (frames > 1 && frames_s > 0.0).then(|| (frames - 1) as f64 / frames_s);

        let (judged_candidates, wrong) = count_flags(detected().map(|r| r.candidate_wrong));
        let (detection_pairs, jumps) = count_flags(detected().map(|r| r.normal_jump));
        let (observations, gated) = count_flags(detected().map(|r| r.gated));

        let detect_ms: Vec<f64> = with_frame().filter_map(|r| r.detect_ms).collect();
        let detect_hz = mean(&detect_ms).filter(|m| *m > 0.0).map(|m| 1000.0 / m);
        let latency_s: Vec<f64> = with_frame().filter_map(|r| r.latency_s).collect();

        let spans = phase_spans(records);
        let searches = spans.iter().filter(|s| s.phase == Phase::Search).count();
        let mut seconds = [None::<f64>; Phase::ALL.len()];
        for span in &spans {
            *seconds[span.phase.index()].get_or_insert(0.0) += span.end_s - span.start_s;
        }
        let entries = Phase::ALL
            .into_iter()
            .zip(seconds)
            .filter_map(|(p, s)| s.map(|s| (p, s)))
            .collect();

        RunSummary {
            ticks: records.len(),
            frames,
            detections,
            duration_s,
            frame_rate_hz,
            judged_candidates,
            wrong_candidate_rate: ratio(wrong, judged_candidates),
            detection_pairs,
            discontinuity_rate: ratio(jumps, detection_pairs),
            detect_ms_median: median(&detect_ms),
            detect_ms_p95: percentile(&detect_ms, 95.0),
            detect_hz,
            latency_s_median: median(&latency_s),
            latency_s_p95: percentile(&latency_s, 95.0),
            observations,
            gated_rate: ratio(gated, observations),
            searches,
            phase_durations_s: PhaseDurations { entries },
        }
    }
}

/// `(number of Some, number of Some(true))`.
fn count_flags(flags: impl Iterator<Item = Option<bool>>) -> (usize, usize) {
    flags
        .flatten()
        .fold((0, 0), |(n, t), f| (n + 1, t + usize::from(f)))
}

fn ratio(num: usize, den: usize) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sums of a few decimal fractions: only rounding error.
    const FLOAT_TOL: f64 = 1e-12;

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < FLOAT_TOL)
    }

    #[test]
    fn median_and_percentile_by_hand() {
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN]), None);
        assert_eq!(median(&[3.0]), Some(3.0));
        assert_eq!(median(&[5.0, 1.0, 3.0]), Some(3.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&[1.0, f64::NAN, 3.0]), Some(2.0));
        let v = [10.0, 20.0, 30.0, 40.0, 50.0];
        assert_eq!(percentile(&v, 0.0), Some(10.0));
        assert_eq!(percentile(&v, 100.0), Some(50.0));
        assert_eq!(percentile(&v, 25.0), Some(20.0));
        // rank 0.9 * 4 = 3.6: 40 + 0.6 * 10.
        assert!(close(percentile(&v, 90.0), 46.0));
        assert_eq!(percentile(&v, -1.0), None);
        assert_eq!(percentile(&v, 100.5), None);
        assert_eq!(percentile(&v, f64::NAN), None);
    }

    #[test]
    fn mean_and_std_dev_by_hand() {
        assert_eq!(mean(&[]), None);
        assert_eq!(mean(&[2.0, 4.0, f64::NAN]), Some(3.0));
        assert_eq!(std_dev(&[1.0]), None);
        // Deviations -2, 0, 2 -> sum of squares 8 over n - 1 = 2 -> sd 2.
        assert!(close(std_dev(&[1.0, 3.0, 5.0]), 2.0));
    }

    /// A control tick without a new frame.
    fn tick(time_s: f64, phase: Phase) -> FrameRecord {
        FrameRecord {
            time_s,
            phase,
            ..FrameRecord::default()
        }
    }

    /// A tick with a new frame in which nothing was detected.
    fn rec(time_s: f64, phase: Phase) -> FrameRecord {
        FrameRecord {
            frame_seq: Some((time_s * 10.0) as u64),
            capture_time_s: Some(time_s - 0.5),
            detect_ms: Some(0.0),
            latency_s: Some(0.5),
            ..tick(time_s, phase)
        }
    }

    fn det(time_s: f64, phase: Phase, wrong: Option<bool>, jump: Option<bool>) -> FrameRecord {
        FrameRecord {
            detected: true,
            markers: 1,
            candidate_wrong: wrong,
            normal_jump: jump,
            gated: Some(false),
            ..rec(time_s, phase)
        }
    }

    #[test]
    fn summary_of_hand_made_records() {
        let mut records = vec![
            rec(0.0, Phase::Takeoff),
            rec(1.0, Phase::Takeoff),
            rec(2.0, Phase::Search),
            rec(3.0, Phase::Search),
            det(4.0, Phase::Approach, Some(false), None),
            det(5.0, Phase::Approach, Some(true), Some(true)),
            det(6.0, Phase::Approach, None, Some(false)),
            rec(7.0, Phase::Search),
            det(8.0, Phase::Descent, Some(false), Some(false)),
            det(9.0, Phase::Descent, Some(false), Some(false)),
            rec(10.0, Phase::Landed),
        ];
        // Detection times 10, 20, ..., 110 ms: mean 60 -> 16.67 Hz, median 60.
        for (i, r) in records.iter_mut().enumerate() {
            r.detect_ms = Some(10.0 * (i + 1) as f64);
            r.latency_s = Some(0.1 * (i + 1) as f64);
        }
        // A frame that was not detected cannot add a candidate or a jump, even if set.
        records[1].candidate_wrong = Some(true);
        records[1].normal_jump = Some(true);
        // One observation rejected by the gate, one the filter could not judge.
        records[5].gated = Some(true);
        records[8].gated = None;
        // Ticks without a frame count for the phases, not for the frame metrics.
        records.extend([
            tick(0.5, Phase::Takeoff),
            tick(4.5, Phase::Approach),
            tick(10.5, Phase::Landed),
        ]);
        records.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));

        let s = RunSummary::from_records(&records);
        assert_eq!(s.ticks, 14);
        assert_eq!(s.frames, 11);
        assert_eq!(s.detections, 5);
        assert_eq!(s.duration_s, 10.5);
        // 10 frame intervals over the 10 s from the first frame to the last.
        assert!(close(s.frame_rate_hz, 1.0));
        assert_eq!(s.judged_candidates, 4);
        assert!(close(s.wrong_candidate_rate, 0.25));
        assert_eq!(s.detection_pairs, 4);
        assert!(close(s.discontinuity_rate, 0.25));
        assert!(close(s.detect_ms_median, 60.0));
        // 10, 20, ..., 110: rank 0.95 * 10 = 9.5 between 100 and 110.
        assert!(close(s.detect_ms_p95, 105.0));
        assert!(close(s.detect_hz, 1000.0 / 60.0));
        assert!(close(s.latency_s_median, 0.6));
        // rank 0.95 * 10 = 9.5 between 1.0 and 1.1.
        assert!(close(s.latency_s_p95, 1.05));
        assert_eq!(s.observations, 4);
        assert!(close(s.gated_rate, 0.25));
        assert_eq!(s.searches, 2);
        let phases: Vec<_> = s.phase_durations_s.iter().collect();
        assert_eq!(
            phases,
            vec![
                (Phase::Takeoff, 2.0),
                (Phase::Search, 3.0),
                (Phase::Approach, 3.0),
                (Phase::Descent, 2.0),
                (Phase::Landed, 0.5),
            ]
        );
        assert_eq!(s.phase_durations_s.get(Phase::Search), Some(3.0));
        assert_eq!(s.phase_durations_s.get(Phase::YawAlign), None);
        let total: f64 = s.phase_durations_s.iter().map(|(_, d)| d).sum();
        assert!(
            (total - s.duration_s).abs() < FLOAT_TOL,
            "phases tile the run"
        );
    }

    #[test]
    fn summary_without_denominators_has_no_rates() {
        let s = RunSummary::from_records(&[]);
        assert_eq!((s.ticks, s.frames), (0, 0));
        assert_eq!(s.frame_rate_hz, None);
        assert_eq!(s.wrong_candidate_rate, None);
        assert_eq!(s.discontinuity_rate, None);
        assert_eq!(s.gated_rate, None);
        assert_eq!(s.detect_hz, None);
        assert!(s.phase_durations_s.is_empty());

        // Ticks but no frame yet: phases, and no frame metric at all.
        let s = RunSummary::from_records(&[tick(0.0, Phase::Takeoff), tick(0.05, Phase::Takeoff)]);
        assert_eq!((s.ticks, s.frames, s.detections), (2, 0, 0));
        assert_eq!(s.frame_rate_hz, None);
        assert_eq!(s.detect_ms_median, None);
        assert_eq!(s.latency_s_median, None);
        assert_eq!(s.latency_s_p95, None);
        assert_eq!(s.phase_durations_s.get(Phase::Takeoff), Some(0.05));

        // Detections on a real vehicle: no truth, so no wrong-candidate rate.
        let s = RunSummary::from_records(&[
            det(0.0, Phase::Approach, None, None),
            det(0.5, Phase::Approach, None, Some(true)),
        ]);
        assert_eq!(s.wrong_candidate_rate, None);
        assert_eq!(s.discontinuity_rate, Some(1.0));
        // All detect_ms zero: no rate rather than infinity.
        assert_eq!(s.detect_hz, None);
    }

    #[test]
    fn summary_serialises_phases_as_an_ordered_object() {
        let s = RunSummary::from_records(&[
            rec(0.0, Phase::Takeoff),
            rec(1.5, Phase::Search),
            rec(2.0, Phase::Search),
        ]);
        let json = serde_json::to_value(&s).expect("serialises");
        assert_eq!(json["phase_durations_s"]["takeoff"], 1.5);
        assert_eq!(json["phase_durations_s"]["search"], 0.5);
        assert_eq!(json["frames"], 3);
        assert!(json["wrong_candidate_rate"].is_null());
    }
}
