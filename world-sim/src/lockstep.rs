//! world-sim's options as the lockstep leader ([`caging_runtime::lockstep::Leader`]): publish
//! tick k, wait for vision-stub's answer and every due agent's (a wall-clock deadline, then
//! the agent is lost), stop at the launcher's gate on its monitor ticks, then step.
//!
//! A robot is lost there, and only there, so that the loss lands on the same tick in every
//! run: the dead-node scan only cuts a wait short for an agent that did not answer.

use std::time::Duration;

use caging_runtime::ResolvedScenario;
use caging_runtime::lockstep::{LeaderConfig, LockstepError, STARTUP_DEADLINE, agent_period_ticks};

#[derive(Debug, Clone)]
pub struct LockstepOptions {
    /// Wall-clock wait for a due agent before it counts as lost.
    pub step_deadline: Duration,
    /// Stop at the launcher's gate on ticks that are multiples of this.
    pub gate_every: Option<u64>,
}

/// The leader's configuration for this scenario.
pub fn leader_config(
    resolved: &ResolvedScenario,
    options: &LockstepOptions,
) -> Result<LeaderConfig, LockstepError> {
    Ok(LeaderConfig {
        agent_period_ticks: agent_period_ticks(resolved)?,
        step_deadline: options.step_deadline,
        gate_every: options.gate_every,
        startup_deadline: STARTUP_DEADLINE,
    })
}
