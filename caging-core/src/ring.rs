//! CCW ring ordering of the alive robots about the object, in fixed storage (no allocation).
//! The ring is recomputed from the alive mask every step, so a lost robot's two neighbours
//! become neighbours without any bookkeeping.

use crate::MAX_ROBOTS;
use glam::DVec2;

const NONE: u8 = u8::MAX;

/// The living robots in counter-clockwise order about the object, and each one's rank in it:
/// the paper numbers the robots R_1..R_n counter-clockwise (section 3.2), and a robot's ring
/// neighbours are whom its closure test and control law look at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ring {
    order: [u8; MAX_ROBOTS],
    rank: [u8; MAX_ROBOTS],
    len: usize,
}

impl Default for Ring {
    fn default() -> Self {
        Self::new()
    }
}

impl Ring {
    /// An empty ring.
    pub const fn new() -> Self {
        Self {
            order: [NONE; MAX_ROBOTS],
            rank: [NONE; MAX_ROBOTS],
            len: 0,
        }
    }

    /// Orders the alive robots by angle about `center` (ties by index, for determinism).
    /// Only the first MAX_ROBOTS entries are considered.
    pub fn update(&mut self, center: DVec2, positions: &[DVec2], alive: &[bool]) {
        let n = positions.len().min(alive.len()).min(MAX_ROBOTS);
        let mut keys = [(0.0f64, 0u8); MAX_ROBOTS];
        let mut len = 0;
        for i in 0..n {
            if alive[i] && positions[i].is_finite() {
                let d = positions[i] - center;
                keys[len] = (d.y.atan2(d.x), i as u8);
                len += 1;
            }
        }
        // In-place sort of a fixed array: no allocation.
        keys[..len].sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        self.rank = [NONE; MAX_ROBOTS];
        for (k, &(_, i)) in keys[..len].iter().enumerate() {
            self.order[k] = i;
            self.rank[i as usize] = k as u8;
        }
        self.len = len;
    }

    /// How many robots are in the ring.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the ring holds no robot.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Robot indices in CCW order.
    pub fn order(&self) -> impl Iterator<Item = usize> + '_ {
        self.order[..self.len].iter().map(|&i| i as usize)
    }

    /// Position of robot `i` in the CCW order.
    pub fn rank(&self, i: usize) -> Option<usize> {
        let r = *self.rank.get(i)?;
        (r != NONE).then_some(r as usize)
    }

    /// (left = previous CCW, right = next CCW); None if `i` is not alive or fewer than 3 are.
    pub fn neighbours(&self, i: usize) -> Option<(usize, usize)> {
        if self.len < 3 {
            return None;
        }
        let k = self.rank(i)?;
        let l = self.order[(k + self.len - 1) % self.len] as usize;
        let r = self.order[(k + 1) % self.len] as usize;
        Some((l, r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relinks_around_lost_robot() {
        let pos: Vec<DVec2> = (0..5).map(|k| DVec2::from_angle(k as f64 * 1.2)).collect();
        let mut alive = vec![true; 5];
        let mut ring = Ring::new();
        ring.update(DVec2::ZERO, &pos, &alive);
        assert_eq!(ring.neighbours(1), Some((0, 2)));
        alive[2] = false;
        ring.update(DVec2::ZERO, &pos, &alive);
        assert_eq!(ring.neighbours(1), Some((0, 3)));
        assert_eq!(ring.neighbours(2), None);
        alive[3] = false;
        alive[4] = false;
        ring.update(DVec2::ZERO, &pos, &alive);
        assert_eq!(ring.neighbours(0), None);
    }
}
