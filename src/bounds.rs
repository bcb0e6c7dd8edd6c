//! Physical bounds on the numbers a user gives, checked once where they are parsed: by clap
//! for flags ([`Bounds::parse`] as a `value_parser`), by the config and calibration readers for
//! file fields ([`Bounds::check`]). docs/safety.md lists every bound and where it comes from.
//!
//! Design decision: one small value type for every range instead of hand-written comparisons,
//! so each refusal reads the same ("... is not a number from 0 to 15 m/s") and a NaN or an
//! infinity is refused by the same comparison that refuses an out-of-range value.

use std::fmt::Display;
use std::str::FromStr;

/// An inclusive range `min..=max` with its unit; `min_exclusive` makes it `min < v <= max`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds<T> {
    /// Smallest allowed value (excluded when `min_exclusive`).
    pub min: T,
    /// Largest allowed value.
    pub max: T,
    /// The values' unit as the user writes it ("m/s", "deg"); "" for a count.
    pub unit: &'static str,
    /// The minimum itself is refused (a length that must be positive).
    pub min_exclusive: bool,
}

impl<T: PartialOrd + Copy + Display + FromStr> Bounds<T> {
    /// `min..=max` in `unit`.
    pub const fn new(min: T, max: T, unit: &'static str) -> Self {
        Bounds {
            min,
            max,
            unit,
            min_exclusive: false,
        }
    }

    /// `min < v <= max` in `unit`.
    pub const fn above(min: T, max: T, unit: &'static str) -> Self {
        Bounds {
            min,
            max,
            unit,
            min_exclusive: true,
        }
    }

    /// Whether `v` is allowed (never for NaN: every comparison with it is false).
    pub fn contains(&self, v: T) -> bool {
        let above_min = if self.min_exclusive {
            v > self.min
        } else {
            v >= self.min
        };
        above_min && v <= self.max
    }

    /// The allowed range in words: "from 0 to 15 m/s", "above 0 and up to 10 m".
    pub fn describe(&self) -> String {
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", self.unit)
        };
        if self.min_exclusive {
            format!("above {} and up to {}{unit}", self.min, self.max)
        } else {
            format!("from {} to {}{unit}", self.min, self.max)
        }
    }

    /// `v` when allowed.
    ///
    /// # Errors
    /// `"{name} = {v}, expected a number {range}"` otherwise.
    pub fn check(&self, name: &str, v: T) -> Result<T, String> {
        if self.contains(v) {
            Ok(v)
        } else {
            Err(format!(
                "{name} = {v}, expected a number {}",
                self.describe()
            ))
        }
    }

    /// Parses a flag's text and checks it: a `value_parser` for clap, which adds the flag's name.
    ///
    /// # Errors
    /// Text that is not a number, or a number out of range, with the range in the message.
    pub fn parse(&self, s: &str) -> Result<T, String> {
        match s.trim().parse::<T>() {
            Ok(v) if self.contains(v) => Ok(v),
            _ => Err(format!("{s:?} is not a number {}", self.describe())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_infinity_and_out_of_range_are_refused_with_the_range() {
        let b = Bounds::new(0.0, 15.0, "m/s");
        assert_eq!(b.parse("15"), Ok(15.0));
        assert_eq!(b.parse("0"), Ok(0.0));
        for bad in ["NaN", "inf", "-inf", "-0.1", "15.01", "1e400", "x", ""] {
            let e = b.parse(bad).expect_err(bad);
            assert!(e.contains("from 0 to 15 m/s"), "{bad}: {e}");
        }
        let positive = Bounds::above(0.0, 10.0, "m");
        assert!(positive.parse("0").is_err() && positive.parse("1e-9").is_ok());
        assert_eq!(
            positive.check("takeoff_height_m", 11.0),
            Err("takeoff_height_m = 11, expected a number above 0 and up to 10 m".into())
        );
    }

    #[test]
    fn integers_too_large_for_their_type_are_refused() {
        let b = Bounds::new(1u32, 100, "");
        assert_eq!(b.parse("100"), Ok(100));
        for bad in ["0", "101", "4294967296", "-1", "1.5"] {
            assert!(b.parse(bad).expect_err(bad).contains("from 1 to 100"));
        }
    }
}
