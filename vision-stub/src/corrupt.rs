//! Fault injection: corrupt one robot's estimates for a time window, so NaN and absurd values
//! travel the real data path and the receiver's validation has to catch them.

use core::fmt;
use core::str::FromStr;

use caging_runtime::Estimate;

/// `--corrupt I@T:D`: robot I's estimates are corrupted from T seconds after start for D
/// seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorruptionWindow {
    pub robot: u32,
    pub start_s: f64,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("corruption spec {spec:?}: {reason} (expected ROBOT@START_S:DURATION_S, e.g. 1@2.5:1)")]
pub struct CorruptionParseError {
    pub spec: String,
    pub reason: &'static str,
}

impl FromStr for CorruptionWindow {
    type Err = CorruptionParseError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let err = |reason| CorruptionParseError {
            spec: spec.to_string(),
            reason,
        };
        let (robot, times) = spec.split_once('@').ok_or_else(|| err("missing '@'"))?;
        let (start, duration) = times.split_once(':').ok_or_else(|| err("missing ':'"))?;
        let robot = robot
            .trim()
            .parse::<u32>()
            .map_err(|_| err("robot is not a non-negative integer"))?;
        let start_s = start
            .trim()
            .parse::<f64>()
            .map_err(|_| err("start is not a number"))?;
        let duration_s = duration
            .trim()
            .parse::<f64>()
            .map_err(|_| err("duration is not a number"))?;
        if !start_s.is_finite() || start_s < 0.0 {
            return Err(err("start must be a finite number of seconds >= 0"));
        }
        if !duration_s.is_finite() || duration_s <= 0.0 {
            return Err(err("duration must be a finite number of seconds > 0"));
        }
        Ok(Self {
            robot,
            start_s,
            duration_s,
        })
    }
}

impl fmt::Display for CorruptionWindow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}@{}:{}", self.robot, self.start_s, self.duration_s)
    }
}

impl CorruptionWindow {
    /// True when `elapsed_s` (seconds since start) lies in `[start, start + duration)`.
    pub fn active(&self, elapsed_s: f64) -> bool {
        elapsed_s >= self.start_s && elapsed_s < self.start_s + self.duration_s
    }
}

/// Corrupts `estimate` when one of `windows` covers its robot at `elapsed_s`; returns whether
/// it did. The corruption cycles with the sequence number through a NaN object position, an
/// absurd (1e12 m) object position and an infinite own heading; the valid flags stay set, so
/// the sample looks like data and only validation can tell.
pub fn apply_corruption(
    windows: &[CorruptionWindow],
    elapsed_s: f64,
    estimate: &mut Estimate,
) -> bool {
    let hit = windows
        .iter()
        .any(|w| w.robot == estimate.robot_id && w.active(elapsed_s));
    if !hit {
        return false;
    }
    match estimate.sequence % 3 {
        0 => estimate.object_pose.x = f64::NAN,
        1 => estimate.object_pose.x = 1.0e12,
        _ => estimate.own_pose.theta = f64::INFINITY,
    }
    estimate.object_valid = 1;
    estimate.own_valid = 1;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_say_why() {
        let w: CorruptionWindow = "2@1.5:0.25".parse().unwrap();
        assert_eq!(
            w,
            CorruptionWindow {
                robot: 2,
                start_s: 1.5,
                duration_s: 0.25
            }
        );
        assert_eq!(w.to_string().parse::<CorruptionWindow>().unwrap(), w);
        for bad in [
            "", "1", "1@2", "x@1:1", "1@-1:1", "1@1:0", "1@nan:1", "1@1:inf",
        ] {
            assert!(bad.parse::<CorruptionWindow>().is_err(), "{bad}");
        }
    }

    #[test]
    fn windows_are_half_open() {
        let w: CorruptionWindow = "0@1:2".parse().unwrap();
        assert!(!w.active(0.999));
        assert!(w.active(1.0));
        assert!(w.active(2.999));
        assert!(!w.active(3.0));
    }
}
