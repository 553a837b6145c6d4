//! The error that stops a plan.

/// An error that stops the plan, naming the step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("step {step} ({primitive}): {msg}")]
pub struct PlanError {
    /// 0-based index of the step in the scenario.
    pub step: usize,
    /// The step's command.
    pub primitive: &'static str,
    /// What is impossible.
    pub msg: String,
}
