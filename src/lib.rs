//! The `caging` launcher: reads a scenario, starts world-sim, vision-stub and one robot-agent
//! per robot as one process group, supervises and records the run, injects faults on request,
//! and writes the report, trace and plots (docs/architecture.md, section 7).

pub mod campaign;
pub mod exit_code;
pub mod faults;
pub mod group;
pub mod hosts;
pub mod monitor;
pub mod observation;
pub mod outcome;
pub mod outputs;
pub mod placement;
pub mod plots;
pub mod recording;
pub mod replay;
pub mod report;
pub mod run;
pub mod soak;
pub mod supervisor;
