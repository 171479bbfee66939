//! A test rig that drives one agent's task one cycle at a time on a mock clock: simulated
//! nanoseconds, no sleeping, synthetic Estimates and teammates' AgentStatus samples.
#![allow(dead_code)]

use caging_core::Mode;
use caging_runtime::{
    AgentStatus, CycleContext, Estimate, OverrunAction, Pose2, ResolvedScenario, Scenario, Task,
};
use robot_agent::{Agent, AgentInputs, CycleOutput};

pub const MS: u64 = 1_000_000;

/// A scenario shipped in scenarios/, resolved.
pub fn shipped(name: &str) -> ResolvedScenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(format!("{name}.toml"));
    Scenario::from_file(&path)
        .and_then(|s| s.resolve())
        .expect("shipped scenario resolves")
}

pub struct Rig {
    pub agent: Agent,
    pub input: AgentInputs,
    pub out: CycleOutput,
    pub now_ns: u64,
    pub period_ns: u64,
    pub robots: usize,
    /// Where every robot is (the estimate reports these; robot 0 is the agent under test).
    pub poses: Vec<Pose2>,
    pub object: Pose2,
    /// Teammates whose statuses are sent each cycle.
    pub talking: Vec<bool>,
    /// Teammates' closure claims in their statuses.
    pub claiming: Vec<bool>,
    /// Age of the estimate's truth when it is taken in.
    pub estimate_age_ns: u64,
    /// The robot's camera sees the object (false: a dropout, `object_valid` = 0).
    pub object_seen: bool,
    sequence: u64,
}

impl Rig {
    /// Agent 0 of `resolved`, every robot on a ring of `ring_m` about the object, starting at
    /// t = 1 s of simulated time.
    pub fn new(resolved: &ResolvedScenario, ring_m: f64) -> Self {
        let n = resolved.robot_count();
        let start = 1_000 * MS;
        let object = Pose2::new(
            resolved.scenario.object.start.x,
            resolved.scenario.object.start.y,
            resolved.scenario.object.start.theta,
        );
        let poses = (0..n)
            .map(|i| {
                let a = i as f64 * core::f64::consts::TAU / n as f64;
                Pose2::new(
                    object.x + ring_m * a.cos(),
                    object.y + ring_m * a.sin(),
                    a + core::f64::consts::PI,
                )
            })
            .collect();
        Self {
            agent: Agent::new(resolved, 0, start).expect("agent 0 exists"),
            input: AgentInputs::default(),
            out: CycleOutput::NONE,
            now_ns: start,
            period_ns: (resolved.agent_timing[0].period_ms * 1e6) as u64,
            robots: n,
            poses,
            object,
            talking: vec![true; n],
            claiming: vec![false; n],
            estimate_age_ns: 10 * MS,
            object_seen: true,
            sequence: 0,
        }
    }

    pub fn estimate(&self) -> Estimate {
        let mut e = Estimate::ZERO;
        e.sequence = self.sequence;
        e.robot_id = 0;
        e.robot_count = self.robots as u32;
        e.truth_stamp_ns = self.now_ns.saturating_sub(self.estimate_age_ns);
        e.publish_stamp_ns = self.now_ns;
        e.own_pose = self.poses[0];
        e.object_pose = self.object;
        e.object_theta_bound = 0.01;
        e.own_valid = 1;
        e.object_valid = 1;
        if !self.object_seen {
            // What vision-stub sends for a frame that missed the object.
            e.object_valid = 0;
            e.object_theta_bound = core::f64::consts::PI;
        }
        for (k, pose) in self.poses.iter().enumerate() {
            e.teammates[k] = *pose;
            e.teammate_valid[k] = 1;
        }
        e
    }

    pub fn status_of(&self, k: usize) -> AgentStatus {
        AgentStatus {
            sequence: self.sequence,
            stamp_ns: self.now_ns - self.period_ns / 2,
            robot_id: k as u32,
            closure_claimed: u8::from(self.claiming[k]),
            ..AgentStatus::ZERO
        }
    }

    /// Fills the inputs as the ports would: the newest estimate and every talking teammate's
    /// status.
    pub fn take_in(&mut self) {
        self.input.clear();
        self.input.estimate = Some(self.estimate());
        for k in 1..self.robots {
            if self.talking[k] {
                let status = self.status_of(k);
                self.input.take_status(&status);
            }
        }
    }

    /// Advances the clock one period and runs one cycle with `cx` as given by `edit`.
    pub fn cycle_with(&mut self, edit: impl FnOnce(&mut CycleContext)) -> CycleOutput {
        self.now_ns += self.period_ns;
        self.sequence += 1;
        self.take_in();
        let mut cx = CycleContext::simulated(self.now_ns);
        edit(&mut cx);
        self.agent.process(&cx, &self.input, &mut self.out);
        self.out
    }

    pub fn cycle(&mut self) -> CycleOutput {
        self.cycle_with(|_| {})
    }

    /// Runs `cycles` cycles; returns the last output.
    pub fn run(&mut self, cycles: usize) -> CycleOutput {
        for _ in 0..cycles {
            self.cycle();
        }
        self.out
    }
}

pub fn is_safe_stop(out: &CycleOutput) -> bool {
    let c = out.control.command;
    out.mode == Mode::SafeStop
        && out.status.inputs_valid == 0
        && c.vx == 0.0
        && c.vy == 0.0
        && c.omega == 0.0
}

pub fn overrun(action: OverrunAction) -> impl FnOnce(&mut CycleContext) {
    move |cx| cx.overrun = action
}
