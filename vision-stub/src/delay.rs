//! A preallocated delay line of WorldStates indexed by tick.

use caging_runtime::WorldState;

/// Holds the last `capacity` ticks of truth; slot `tick % capacity` holds tick `tick`.
#[derive(Debug, Clone)]
pub struct DelayLine {
    slots: Vec<WorldState>,
    filled: Vec<bool>,
    newest: Option<u64>,
}

impl DelayLine {
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            slots: vec![WorldState::ZERO; capacity],
            filled: vec![false; capacity],
            newest: None,
        }
    }

    pub fn capacity(&self) -> usize {
        self.slots.len()
    }

    /// The newest tick stored.
    pub fn newest_tick(&self) -> Option<u64> {
        self.newest
    }

    pub fn clear(&mut self) {
        self.filled.fill(false);
        self.newest = None;
    }

    /// Stores `state`. A tick older than the newest one means the world restarted: the line
    /// is cleared first. Returns true when that happened.
    pub fn push(&mut self, state: &WorldState) -> bool {
        let restarted = self.newest.is_some_and(|n| state.tick < n);
        if restarted {
            self.clear();
        }
        let idx = (state.tick % self.slots.len() as u64) as usize;
        self.slots[idx] = *state;
        self.filled[idx] = true;
        self.newest = Some(self.newest.map_or(state.tick, |n| n.max(state.tick)));
        restarted
    }

    /// The truth of exactly `tick`, when still held.
    pub fn get(&self, tick: u64) -> Option<&WorldState> {
        let idx = (tick % self.slots.len() as u64) as usize;
        (self.filled[idx] && self.slots[idx].tick == tick).then(|| &self.slots[idx])
    }

    /// The truth of `tick`, or else of the newest tick before it still held.
    pub fn at_or_before(&self, tick: u64) -> Option<&WorldState> {
        let oldest = tick.saturating_sub(self.slots.len() as u64 - 1);
        (oldest..=tick).rev().find_map(|t| self.get(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(tick: u64) -> WorldState {
        let mut w = WorldState::ZERO;
        w.tick = tick;
        w
    }

    #[test]
    fn holds_exactly_the_last_capacity_ticks() {
        let mut line = DelayLine::new(5);
        for t in 0..20 {
            line.push(&state(t));
        }
        assert!(line.get(14).is_none());
        for t in 15..20 {
            assert_eq!(line.get(t).unwrap().tick, t);
        }
        assert_eq!(line.newest_tick(), Some(19));
    }

    #[test]
    fn a_missing_tick_falls_back_to_the_one_before() {
        let mut line = DelayLine::new(8);
        for t in [1, 2, 3, 6] {
            line.push(&state(t));
        }
        assert!(line.get(5).is_none());
        assert_eq!(line.at_or_before(5).unwrap().tick, 3);
        assert!(line.at_or_before(0).is_none());
    }

    #[test]
    fn an_older_tick_means_a_restart() {
        let mut line = DelayLine::new(8);
        line.push(&state(100));
        assert!(line.push(&state(3)));
        assert!(line.get(100).is_none());
        assert_eq!(line.newest_tick(), Some(3));
    }
}
