//! From truth to each robot's [`Estimate`]: frame schedule, latency, noise, dropouts and the
//! object pose from the team's bearings.

use caging_runtime::scenario::PerceptionMode;
use caging_runtime::{Estimate, MAX_ROBOTS, Pose2, ResolvedScenario, WorldState};
use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha12Rng;
use rand_distr::StandardNormal;

use crate::bearings::{BearingSolver, SolveFailure, corner_visible, wrap_angle};
use crate::delay::DelayLine;

/// Stream of the perception generator within the scenario seed (other consumers of the seed
/// use other streams or other generators, so their draws never correlate with ours).
const RNG_STREAM: u64 = 0x7669_7369_6f6e; // "vision"

/// Extra ticks the delay line holds beyond latency + one frame, so a late cycle still finds
/// the exact truth it needs.
const DELAY_SLACK_TICKS: usize = 64;

/// A frame that [`Estimator::poll_frame`] produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// Frame index k (frame k is due at tick ceil(k · ticks_per_frame)).
    pub frame: u64,
    /// The tick at which the frame was due.
    pub due_tick: u64,
    /// The truth tick the estimates derive from: `due_tick − latency_ticks`, unless that tick
    /// never arrived (then the newest tick before it; `exact` is false).
    pub truth_tick: u64,
    pub exact: bool,
}

/// Counters of what the estimator did, for the exit log and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EstimatorStats {
    pub truths_received: u64,
    pub frames_published: u64,
    /// Due frames never produced because the loop fell behind (a newer frame was due first).
    pub frames_skipped: u64,
    /// Frames that could not be produced because no truth that old is held yet.
    pub frames_without_truth: u64,
    /// Frames produced from an older truth than due because the due tick never arrived.
    pub frames_inexact: u64,
    /// Frames where the team's bearings gave no object estimate (every robot invalid).
    pub object_solve_failures: u64,
    pub world_restarts: u64,
}

/// The perception of the whole team. Allocates only in [`Estimator::new`].
#[derive(Debug, Clone)]
pub struct Estimator {
    robot_count: usize,
    mode: PerceptionMode,
    latency_ticks: u64,
    ticks_per_frame: f64,
    position_std: f64,
    orientation_std: f64,
    bearing_std: f64,
    dropout: f64,
    bound_sigma: f64,
    delay: DelayLine,
    next_frame: u64,
    published_any: bool,
    rng: ChaCha12Rng,
    solver: BearingSolver,
    corners_body: Vec<Vector2<f64>>,
    corners_world: Vec<Vector2<f64>>,
    self_localisation: Vec<Pose2>,
    object_seen: Vec<bool>,
    last_object: Option<Vector3<f64>>,
    last_failure: Option<SolveFailure>,
    sequences: Vec<u64>,
    stats: EstimatorStats,
}

impl Estimator {
    pub fn new(scenario: &ResolvedScenario) -> Self {
        let p = &scenario.scenario.perception;
        let n = scenario.robot_count().min(MAX_ROBOTS);
        let ticks_per_frame = scenario.scenario.world.rate_hz / p.rate_hz;
        let capacity =
            scenario.latency_ticks as usize + ticks_per_frame.ceil() as usize + DELAY_SLACK_TICKS;
        let mut rng = ChaCha12Rng::seed_from_u64(scenario.scenario.seed);
        rng.set_stream(RNG_STREAM);
        let corners_body: Vec<_> = scenario
            .object_vertices
            .iter()
            .map(|v| Vector2::new(v[0], v[1]))
            .collect();
        Self {
            robot_count: n,
            mode: p.mode,
            latency_ticks: scenario.latency_ticks,
            ticks_per_frame,
            position_std: p.position_std_m,
            orientation_std: p.orientation_std_rad,
            bearing_std: p.bearing_std_rad,
            dropout: p.dropout_probability,
            bound_sigma: p.bound_sigma,
            delay: DelayLine::new(capacity),
            next_frame: 0,
            published_any: false,
            rng,
            solver: BearingSolver::new(
                &scenario.object_vertices,
                n,
                p.bearing_std_rad,
                p.position_std_m,
            ),
            corners_world: corners_body.clone(),
            corners_body,
            self_localisation: vec![Pose2::ZERO; n],
            object_seen: vec![false; n],
            last_object: None,
            last_failure: None,
            sequences: vec![0; n],
            stats: EstimatorStats::default(),
        }
    }

    pub fn robot_count(&self) -> usize {
        self.robot_count
    }

    pub fn latency_ticks(&self) -> u64 {
        self.latency_ticks
    }

    /// World ticks per camera frame (world.rate_hz / perception.rate_hz).
    pub fn ticks_per_frame(&self) -> f64 {
        self.ticks_per_frame
    }

    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    /// Why the last bearings solve failed, if it did.
    pub fn last_solve_failure(&self) -> Option<SolveFailure> {
        self.last_failure
    }

    /// The tick at which frame `k` is due: the first tick ≥ k · ticks_per_frame.
    pub fn due_tick(&self, frame: u64) -> u64 {
        (frame as f64 * self.ticks_per_frame - 1.0e-9)
            .ceil()
            .max(0.0) as u64
    }

    /// The newest frame due at or before `tick`.
    fn frame_due_by(&self, tick: u64) -> u64 {
        let mut k = ((tick as f64 + 1.0e-9) / self.ticks_per_frame).floor() as u64;
        while self.due_tick(k + 1) <= tick {
            k += 1;
        }
        while k > 0 && self.due_tick(k) > tick {
            k -= 1;
        }
        k
    }

    /// Feeds one truth sample into the delay line.
    pub fn push_truth(&mut self, state: &WorldState) {
        self.stats.truths_received += 1;
        if self.delay.push(state) {
            self.stats.world_restarts += 1;
            self.next_frame = 0;
            self.published_any = false;
            self.last_object = None;
        }
    }

    /// When a frame is due by the newest truth received, computes every robot's estimate for
    /// it into `out[..robot_count]` (sequence numbers assigned, `publish_stamp_ns` left 0 for
    /// the caller to stamp) and says which frame it was. Frame k uses the truth of tick
    /// `due_tick(k) − latency_ticks` exactly.
    pub fn poll_frame(&mut self, out: &mut [Estimate]) -> Option<FrameInfo> {
        let newest = self.delay.newest_tick()?;
        let frame = self.frame_due_by(newest);
        if frame < self.next_frame {
            return None;
        }
        if self.published_any {
            self.stats.frames_skipped += frame - self.next_frame;
        }
        self.next_frame = frame + 1;
        let due_tick = self.due_tick(frame);
        let Some(target) = due_tick.checked_sub(self.latency_ticks) else {
            self.stats.frames_without_truth += 1;
            return None;
        };
        // A stack copy (no allocation): the estimation below needs `&mut self`.
        let Some(truth) = self.delay.at_or_before(target).copied() else {
            self.stats.frames_without_truth += 1;
            return None;
        };
        let exact = truth.tick == target;
        let truth_tick = truth.tick;
        if !exact {
            self.stats.frames_inexact += 1;
        }
        self.estimate_frame(&truth, out);
        self.published_any = true;
        Some(FrameInfo {
            frame,
            due_tick,
            truth_tick,
            exact,
        })
    }

    /// Every robot's estimate from `truth` (one camera frame of the whole team), into
    /// `out[..robot_count]`. Draws the same number of random numbers whatever the truth, so a
    /// seed gives the same noise stream in every run.
    pub fn estimate_frame(&mut self, truth: &WorldState, out: &mut [Estimate]) {
        let n = self.robot_count;
        assert!(out.len() >= n, "need one Estimate per robot");
        let robots = truth.robots();
        let present = |j: usize| robots.get(j).is_some_and(|r| r.present == 1);

        // Each robot's own (noisy) self-localisation, shared with the team.
        for j in 0..n {
            let (ex, ey, et) = (self.normal(), self.normal(), self.normal());
            self.self_localisation[j] = match robots.get(j) {
                Some(r) if r.present == 1 => Pose2::new(
                    r.pose.x + self.position_std * ex,
                    r.pose.y + self.position_std * ey,
                    r.pose.theta + self.orientation_std * et,
                ),
                _ => Pose2::ZERO,
            };
        }
        // Whether each robot's camera saw the object this frame.
        for j in 0..n {
            let dropped = self.dropped();
            self.object_seen[j] = present(j) && !dropped;
        }

        let team_object = match self.mode {
            PerceptionMode::Bearings => self.solve_bearings(truth),
            PerceptionMode::Pose => None,
        };

        for (i, e) in out[..n].iter_mut().enumerate() {
            *e = Estimate::ZERO;
            e.sequence = self.sequences[i];
            self.sequences[i] += 1;
            e.truth_tick = truth.tick;
            e.truth_stamp_ns = truth.truth_stamp_ns;
            e.robot_id = i as u32;
            e.robot_count = n as u32;
            if present(i) {
                e.own_valid = 1;
                e.own_pose = self.self_localisation[i];
            }

            match self.mode {
                PerceptionMode::Bearings => {
                    if let (true, Some((pose, bound))) = (self.object_seen[i], team_object) {
                        e.object_valid = 1;
                        e.object_pose = pose;
                        e.object_theta_bound = bound;
                    }
                }
                PerceptionMode::Pose => {
                    let (ex, ey, et) = (self.normal(), self.normal(), self.normal());
                    if self.object_seen[i] {
                        let o = truth.object_pose;
                        e.object_valid = 1;
                        e.object_pose = Pose2::new(
                            o.x + self.position_std * ex,
                            o.y + self.position_std * ey,
                            o.theta + self.orientation_std * et,
                        );
                        e.object_theta_bound =
                            (self.bound_sigma * self.orientation_std).min(core::f64::consts::PI);
                    }
                }
            }
            if e.object_valid == 0 {
                // Nothing seen: a meaningless pose and the widest bound, flagged invalid.
                e.object_theta_bound = core::f64::consts::PI;
            }

            for j in 0..n {
                if j == i {
                    e.teammates[j] = e.own_pose;
                    e.teammate_valid[j] = e.own_valid;
                    continue;
                }
                let dropped = self.dropped();
                let pose = match self.mode {
                    // Teammates report their own self-localisation.
                    PerceptionMode::Bearings => self.self_localisation[j],
                    // Every pose seen with its own noise.
                    PerceptionMode::Pose => {
                        let (ex, ey, et) = (self.normal(), self.normal(), self.normal());
                        robots.get(j).map_or(Pose2::ZERO, |r| {
                            Pose2::new(
                                r.pose.x + self.position_std * ex,
                                r.pose.y + self.position_std * ey,
                                r.pose.theta + self.orientation_std * et,
                            )
                        })
                    }
                };
                if present(j) && !dropped {
                    e.teammates[j] = pose;
                    e.teammate_valid[j] = 1;
                }
            }
        }
        self.stats.frames_published += 1;
    }

    /// The team's object pose and orientation bound from every seeing robot's bearings.
    fn solve_bearings(&mut self, truth: &WorldState) -> Option<(Pose2, f64)> {
        let n = self.robot_count;
        let robots = truth.robots();
        let o = truth.object_pose;
        let (s, c) = o.theta.sin_cos();
        for (w, v) in self.corners_world.iter_mut().zip(&self.corners_body) {
            *w = Vector2::new(o.x + c * v.x - s * v.y, o.y + s * v.x + c * v.y);
        }
        self.solver.clear();
        for j in 0..n {
            let observer = robots
                .get(j)
                .is_some_and(|r| r.present == 1 && r.alive == 1)
                && self.object_seen[j];
            let true_position = robots
                .get(j)
                .map_or(Vector2::zeros(), |r| Vector2::new(r.pose.x, r.pose.y));
            if observer {
                let own = self.self_localisation[j];
                self.solver.set_observer(j, Vector2::new(own.x, own.y));
            }
            for m in 0..self.corners_world.len() {
                let noise = self.normal();
                if observer && corner_visible(&self.corners_world, m, true_position) {
                    let d = self.corners_world[m] - true_position;
                    let bearing = d.y.atan2(d.x) + self.bearing_std * noise;
                    self.solver.set_bearing(j, m, bearing);
                }
            }
        }
        match self.solver.solve(self.last_object) {
            Ok(solution) => {
                self.last_failure = None;
                self.last_object = Some(solution.pose);
                let bound = (self.bound_sigma * solution.sigma_theta()).min(core::f64::consts::PI);
                let q = solution.pose;
                Some((Pose2::new(q.x, q.y, wrap_angle(q.z)), bound))
            }
            Err(failure) => {
                self.last_failure = Some(failure);
                self.stats.object_solve_failures += 1;
                None
            }
        }
    }

    fn normal(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }

    /// One dropout draw (always drawn, so the stream does not depend on the truth).
    fn dropped(&mut self) -> bool {
        let u: f64 = self.rng.random();
        u < self.dropout
    }
}
