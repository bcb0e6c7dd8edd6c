//! The single-marker choice rules between the two circle-pose candidates (fiducials.md §6.1,
//! §6.2): the original "arclength" rule and the Ellipse branch's radial edge lines.
//!
//! Owns the scores and the decisions. Refuses to break a tie by candidate order: a tie goes to
//! the candidate closer to the previous frame's choice (ours), which the caller passes in.

use super::ring::{GreyView, RingSamples, SampleEllipse};

/// Samples per radial line (§6.2).
pub const RADIAL_SAMPLES: usize = 80;
/// Radial line scale for a dark (tooth) half-cell: crosses the centre → tooth edge.
pub const RADIAL_SCALE_DARK: f64 = 1.5;
/// Radial line scale for a bright (gap) half-cell: crosses the gap → outer ring edge.
pub const RADIAL_SCALE_BRIGHT: f64 = 2.5;
/// Score given to a radial rule candidate per missing edge, so that the score orders first by
/// edge count: larger than any variance of indices in 0..80.
pub const RADIAL_MISSING_EDGE_PENALTY: f64 = (RADIAL_SAMPLES * RADIAL_SAMPLES) as f64;

/// Which candidate a rule chose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Choice {
    /// Candidate 0 is better.
    First,
    /// Candidate 1 is better.
    Second,
    /// The rule cannot tell them apart; use the previous frame's choice.
    Tie,
}

/// The arclength rule (§6.1): the lower circular variance of the ring's edge phases wins.
pub fn arclength_choice(var: [f64; 2]) -> Choice {
    if var[0] < var[1] {
        Choice::First
    } else if var[1] < var[0] {
        Choice::Second
    } else {
        Choice::Tie
    }
}

/// One candidate's radial edge statistics (§6.2 step 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadialEdges {
    /// How many of the 2n lines found an edge.
    pub num_edges: u32,
    /// Sample variance of the found edge indices (n − 1 denominator); infinite below 2 edges.
    pub variance: f64,
}

impl RadialEdges {
    /// A score, lower better, ordered first by missing edges then by variance.
    pub fn score(&self, cells: u32) -> f64 {
        let var = if self.variance.is_finite() {
            self.variance
        } else {
            RADIAL_MISSING_EDGE_PENALTY
        };
        (cells.saturating_sub(self.num_edges)) as f64 * RADIAL_MISSING_EDGE_PENALTY + var
    }
}

/// Runs the radial lines for one candidate whose ring read is `ring` on `ellipse` (§6.2 steps
/// 1–5). A line with any sample outside the image counts as "no edge" (W10).
pub fn radial_edges(
    img: &GreyView<'_>,
    ellipse: &SampleEllipse,
    ring: &RingSamples,
    bits: u32,
) -> RadialEdges {
    let cells = 2 * bits as usize;
    let (mut count, mut sum, mut sum_sq) = (0u32, 0.0f64, 0.0f64);
    for a in 0..cells {
        let pos = ring.half_cell_index(a);
        let scale = if ring.binary[pos] == 0 {
            RADIAL_SCALE_DARK
        } else {
            RADIAL_SCALE_BRIGHT
        };
        let (sin_tau, cos_tau) = ring.sin_cos(pos);
        let mut first_bright = false;
        let mut edge: Option<usize> = None;
        let mut outside = false;
        for j in 0..RADIAL_SAMPLES {
            let sigma = scale - 0.25 + j as f64 * (0.5 / RADIAL_SAMPLES as f64);
            let (x, y) = ellipse.point_at(sin_tau, cos_tau, sigma);
            let Some(g) = img.bilinear(x, y) else {
                outside = true;
                break;
            };
            let bright = g > ring.mean;
            if j == 0 {
                first_bright = bright;
                if !bright {
                    break;
                }
            } else if !bright && edge.is_none() {
                edge = Some(j);
            }
        }
        if outside || !first_bright {
            continue;
        }
        if let Some(j) = edge {
            count += 1;
            sum += j as f64;
            sum_sq += (j * j) as f64;
        }
    }
    let variance = if count >= 2 {
        let c = count as f64;
        ((sum_sq - sum * sum / c) / (c - 1.0)).max(0.0)
    } else {
        f64::INFINITY
    };
    RadialEdges {
        num_edges: count,
        variance,
    }
}

/// The radial rule's decision (§6.2 step 6).
pub fn radial_choice(edges: [RadialEdges; 2], cells: u32) -> Choice {
    let [a, b] = edges;
    if a.num_edges == cells && b.num_edges == cells {
        if a.variance < b.variance {
            Choice::First
        } else if b.variance < a.variance {
            Choice::Second
        } else {
            Choice::Tie
        }
    } else if a.num_edges > b.num_edges {
        Choice::First
    } else if b.num_edges > a.num_edges {
        Choice::Second
    } else {
        Choice::Tie
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arclength_prefers_lower_variance() {
        assert_eq!(arclength_choice([0.1, 0.2]), Choice::First);
        assert_eq!(arclength_choice([0.3, 0.2]), Choice::Second);
        assert_eq!(arclength_choice([0.2, 0.2]), Choice::Tie);
    }

    #[test]
    fn radial_prefers_more_edges_then_lower_variance() {
        let full = |v| RadialEdges {
            num_edges: 16,
            variance: v,
        };
        let part = RadialEdges {
            num_edges: 12,
            variance: 0.0,
        };
        assert_eq!(radial_choice([full(3.0), full(1.0)], 16), Choice::Second);
        assert_eq!(radial_choice([full(1.0), full(3.0)], 16), Choice::First);
        assert_eq!(radial_choice([part, full(9.0)], 16), Choice::Second);
        assert_eq!(radial_choice([part, part], 16), Choice::Tie);
        assert!(full(9.0).score(16) < part.score(16));
    }
}
