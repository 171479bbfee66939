//! The agent's own track of the object: the last frames' sightings, in fixed storage.
//!
//! - **Dropouts.** A frame in which this robot's camera missed the object leaves the last
//!   sighting in use; its age widens the orientation interval by ω·age, so holding it is
//!   sound, and the robot does not drop to SafeStop (and its claim) on every missed frame.
//! - **Orientation filter.** Each frame's orientation θ_j comes with a bound b_j (k·σ_j at
//!   `bound_sigma` k) and independent noise. The mean of the newest N sightings has the bound
//!   √(Σ b_j²)/N, and, while the object turns no faster than ω, lies within
//!   ω·(t − t̄_N) of the orientation at time t (t̄_N the mean truth time of the N). So
//!   Δ_N = √(Σ b_j²)/N + ω·(t − t̄_N) covers the truth at t; the track takes the N with the
//!   smallest Δ_N. N is chosen from the bounds and times only, never from the values, so the
//!   choice adds no bias. With σ = 0.08 rad at 100 Hz and ω = 1 rad/s, Δ drops from
//!   0.24 to about 0.12 rad with fresh sightings, from 0.285 to about 0.165 rad with
//!   hexagon-6-noisy's 40 ms latency and 5 ms period.
//! - **Rate.** A least-squares slope of θ over the track estimates |ω| with its standard error;
//!   [`ObjectTrack::omega_bound`] widens the assumed bound when the rate the sightings surely
//!   show approaches it (see there).
//!
//! A sighting outside the interval the track predicts for it (beyond both bounds) means the
//! history, or the bound ω, is wrong: the track restarts from it.

use glam::DVec2;

/// Sightings kept: 320 ms at 100 Hz, long enough for the rate's slope.
pub const TRACK_LEN: usize = 32;

/// One frame's view of the object.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sighting {
    pub position: DVec2,
    pub theta: f64,
    /// k·σ of `theta` (rad).
    pub theta_bound: f64,
    /// When the truth it was made from was taken (ns).
    pub truth_ns: u64,
    /// When this agent received it (ns).
    pub received_ns: u64,
}

/// What the track says about the object for a cycle at `now`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectView {
    /// The newest sighting's position.
    pub position: DVec2,
    /// The filtered orientation.
    pub theta: f64,
    /// Half-width of the interval about `theta` that holds the orientation at the horizon
    /// (rad, not capped).
    pub delta: f64,
    /// Sightings the filtered orientation averages.
    pub averaged: usize,
    /// The newest sighting's receipt time (ns).
    pub received_ns: u64,
    /// The newest sighting's truth time (ns).
    pub truth_ns: u64,
    /// The rotation rate bound used for `delta` (rad/s).
    pub omega_bound: f64,
}

/// Least-squares rate of the track: ω̂ and its standard error (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateEstimate {
    pub omega: f64,
    pub std_err: f64,
    pub samples: usize,
}

fn wrap(a: f64) -> f64 {
    (a + core::f64::consts::PI).rem_euclid(core::f64::consts::TAU) - core::f64::consts::PI
}

/// The agent's last [`TRACK_LEN`] sightings of the object, newest first.
#[derive(Debug, Clone)]
pub struct ObjectTrack {
    ring: [Sighting; TRACK_LEN],
    /// Index of the newest sighting.
    head: usize,
    len: usize,
    /// `bound_sigma`: a sighting's bound is this many σ.
    sigmas: f64,
    /// `controller.object_omega_max_rps`.
    assumed_omega: f64,
    restarts: u64,
}

impl ObjectTrack {
    /// An empty track whose sightings' bounds are `bound_sigma` standard deviations, for an
    /// object assumed to turn no faster than `assumed_omega` (rad/s).
    pub fn new(bound_sigma: f64, assumed_omega: f64) -> Self {
        Self {
            ring: [Sighting::default(); TRACK_LEN],
            head: 0,
            len: 0,
            sigmas: if bound_sigma.is_finite() && bound_sigma > 0.0 {
                bound_sigma
            } else {
                1.0
            },
            assumed_omega: assumed_omega.max(0.0),
            restarts: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Times a sighting disagreed with the track and restarted it.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Forgets every sighting (after a rejected estimate: what came before is suspect too).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The `k`-th newest sighting (0 the newest).
    fn nth(&self, k: usize) -> &Sighting {
        &self.ring[(self.head + TRACK_LEN - k) % TRACK_LEN]
    }

    /// The newest sighting.
    pub fn newest(&self) -> Option<&Sighting> {
        (self.len > 0).then(|| self.nth(0))
    }

    /// Adds a sighting; one no newer than the newest is ignored, one the track cannot explain
    /// at its rate bound restarts it.
    pub fn push(&mut self, s: Sighting) {
        let finite = s.position.is_finite() && s.theta.is_finite() && s.theta_bound.is_finite();
        if !finite || s.theta_bound < 0.0 {
            return;
        }
        if let Some(newest) = self.newest() {
            if s.truth_ns <= newest.truth_ns {
                return;
            }
            let omega = self.omega_bound();
            if let Some((theta, delta, _)) = self.orientation_at(s.truth_ns, omega)
                && wrap(s.theta - theta).abs() > delta + s.theta_bound
            {
                self.restarts += 1;
                self.len = 0;
            }
        }
        self.head = (self.head + 1) % TRACK_LEN;
        self.ring[self.head] = s;
        self.len = (self.len + 1).min(TRACK_LEN);
    }

    /// The filtered orientation for time `at_ns` at rate bound `omega`: (θ̂, Δ, N averaged).
    fn orientation_at(&self, at_ns: u64, omega: f64) -> Option<(f64, f64, usize)> {
        let newest = self.newest()?;
        let mut best: Option<(f64, f64, usize)> = None;
        let (mut sum_offset, mut sum_b2, mut sum_t) = (0.0, 0.0, 0.0);
        for k in 0..self.len {
            let s = self.nth(k);
            // Angles as offsets from the newest: the mean of wrapped offsets, no jump at ±π.
            sum_offset += wrap(s.theta - newest.theta);
            sum_b2 += s.theta_bound * s.theta_bound;
            sum_t += at_ns.saturating_sub(s.truth_ns) as f64 / 1e9;
            let n = (k + 1) as f64;
            let delta = sum_b2.sqrt() / n + omega * (sum_t / n);
            if best.is_none_or(|(_, d, _)| delta < d) {
                best = Some((wrap(newest.theta + sum_offset / n), delta, k + 1));
            }
        }
        best
    }

    /// The object as this track sees it for a cycle at `now_ns` whose command holds until
    /// `now_ns + horizon_ns`, with the orientation interval at the track's rate bound.
    pub fn view(&self, now_ns: u64, horizon_ns: u64) -> Option<ObjectView> {
        let newest = *self.newest()?;
        let omega = self.omega_bound();
        let (theta, delta, averaged) = self.orientation_at(now_ns + horizon_ns, omega)?;
        Some(ObjectView {
            position: newest.position,
            theta,
            delta,
            averaged,
            received_ns: newest.received_ns,
            truth_ns: newest.truth_ns,
            omega_bound: omega,
        })
    }

    /// The least-squares slope of θ over the track, with its standard error from the
    /// sightings' bounds (σ_j = b_j / k). None with fewer than 3 sightings or no time spread.
    pub fn rate(&self) -> Option<RateEstimate> {
        if self.len < 3 {
            return None;
        }
        let newest = *self.newest()?;
        let n = self.len as f64;
        let (mut st, mut sa) = (0.0, 0.0);
        for k in 0..self.len {
            let s = self.nth(k);
            st -= newest.truth_ns.saturating_sub(s.truth_ns) as f64 / 1e9;
            sa += wrap(s.theta - newest.theta);
        }
        let (mt, ma) = (st / n, sa / n);
        let (mut stt, mut sta, mut var) = (0.0, 0.0, 0.0);
        for k in 0..self.len {
            let s = self.nth(k);
            let t = -(newest.truth_ns.saturating_sub(s.truth_ns) as f64 / 1e9) - mt;
            stt += t * t;
            sta += t * (wrap(s.theta - newest.theta) - ma);
            let sigma = s.theta_bound / self.sigmas;
            var += t * t * sigma * sigma;
        }
        if stt <= 0.0 {
            return None;
        }
        Some(RateEstimate {
            omega: sta / stt,
            std_err: var.sqrt() / stt,
            samples: self.len,
        })
    }

    /// The rotation-rate bound the track uses: the assumed one
    /// (`controller.object_omega_max_rps`), raised to twice the rate the track surely shows (|ω̂| less `bound_sigma`
    /// standard errors) once that exceeds half of it. Δ = ω·age is only as good as ω: an
    /// object seen turning at more than half the assumed bound has used up the headroom that
    /// bound was to keep, so the agents keep it again (a factor 2 over what they see) rather
    /// than trust a guess the object is near breaking.
    pub fn omega_bound(&self) -> f64 {
        let seen = self
            .rate()
            .map_or(0.0, |r| (r.omega.abs() - self.sigmas * r.std_err).max(0.0));
        self.assumed_omega.max(2.0 * seen)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME_NS: u64 = 10_000_000;

    fn sighting(k: u64, theta: f64, bound: f64) -> Sighting {
        Sighting {
            position: DVec2::new(0.01 * k as f64, 0.0),
            theta,
            theta_bound: bound,
            truth_ns: k * FRAME_NS,
            received_ns: k * FRAME_NS + 40_000_000,
        }
    }

    /// A seeded normal stream (Box-Muller on SplitMix64), independent of any crate.
    struct Noise(u64);
    impl Noise {
        fn unit(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.unit().max(1e-300), self.unit());
            (-2.0 * u.ln()).sqrt() * (core::f64::consts::TAU * v).cos()
        }
    }

    #[test]
    fn one_sighting_gives_its_own_bound_plus_the_turn_over_its_age() {
        let mut track = ObjectTrack::new(3.0, 1.0);
        track.push(sighting(1, 0.5, 0.24));
        let view = track.view(FRAME_NS + 40_000_000, 5_000_000).unwrap();
        assert_eq!(view.averaged, 1);
        assert!((view.theta - 0.5).abs() < 1e-12);
        assert!((view.delta - (0.24 + 0.045)).abs() < 1e-9, "{view:?}");
    }

    #[test]
    fn averaging_noisy_frames_narrows_the_interval_and_it_still_holds_the_truth() {
        // σ 0.08 rad at 100 Hz, the object turning at 0.8 rad/s under a 1 rad/s bound.
        let (sigma, omega_true, omega) = (0.08, 0.8, 1.0);
        let mut noise = Noise(7);
        let mut track = ObjectTrack::new(3.0, omega);
        let (mut misses, mut checks, mut widths) = (0, 0, 0.0);
        for k in 0..2000u64 {
            let t = k as f64 * 0.01;
            track.push(sighting(
                k,
                wrap(omega_true * t + sigma * noise.normal()),
                3.0 * sigma,
            ));
            if k < TRACK_LEN as u64 {
                continue;
            }
            // A cycle 40 ms after the truth, its command held 5 ms.
            let now = k * FRAME_NS + 40_000_000;
            let view = track.view(now, 5_000_000).unwrap();
            let truth = omega_true * (now + 5_000_000) as f64 / 1e9;
            checks += 1;
            widths += view.delta;
            misses += usize::from(wrap(truth - view.theta).abs() > view.delta);
        }
        let mean_width = widths / checks as f64;
        assert!(
            mean_width < 0.6 * (3.0 * sigma + omega * 0.045),
            "mean Δ {mean_width}"
        );
        // A 3σ bound misses 0.27 % of the time; allow for the seeded sample.
        assert!(
            (misses as f64) < 0.005 * checks as f64,
            "{misses} of {checks} intervals missed the truth"
        );
    }

    #[test]
    fn a_sighting_the_track_cannot_explain_restarts_it() {
        let mut track = ObjectTrack::new(3.0, 1.0);
        for k in 0..10 {
            track.push(sighting(k, 0.0, 0.03));
        }
        assert_eq!(track.len(), 10);
        track.push(sighting(10, 1.0, 0.03));
        assert_eq!((track.len(), track.restarts()), (1, 1));
        let view = track.view(10 * FRAME_NS, 0).unwrap();
        assert!((view.theta - 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_old_or_repeated_sighting_is_ignored() {
        let mut track = ObjectTrack::new(3.0, 1.0);
        track.push(sighting(5, 0.1, 0.03));
        track.push(sighting(5, 0.9, 0.03));
        track.push(sighting(4, 0.9, 0.03));
        assert_eq!(track.len(), 1);
        assert_eq!(track.newest().unwrap().theta, 0.1);
    }

    #[test]
    fn angles_average_across_the_wrap() {
        let mut track = ObjectTrack::new(3.0, 0.0);
        let pi = core::f64::consts::PI;
        track.push(sighting(1, pi - 0.01, 0.03));
        track.push(sighting(2, -pi + 0.01, 0.03));
        let view = track.view(2 * FRAME_NS, 0).unwrap();
        assert_eq!(view.averaged, 2);
        assert!(wrap(view.theta - pi).abs() < 1e-9, "{}", view.theta);
    }

    #[test]
    fn the_rate_bound_stays_assumed_for_a_still_object_and_doubles_a_fast_seen_turn() {
        let mut noise = Noise(11);
        let mut still = ObjectTrack::new(3.0, 1.0);
        let mut turning = ObjectTrack::new(3.0, 1.0);
        for k in 0..TRACK_LEN as u64 {
            let t = k as f64 * 0.01;
            still.push(sighting(k, 0.01 * noise.normal(), 0.03));
            turning.push(sighting(k, 0.9 * t + 0.01 * noise.normal(), 0.03));
        }
        assert_eq!(still.omega_bound(), 1.0);
        let rate = turning.rate().unwrap();
        assert!((rate.omega - 0.9).abs() < 0.1, "{rate:?}");
        let bound = turning.omega_bound();
        assert!(bound > 1.5 && bound < 1.8 + 1e-9, "{bound}");
    }
}
