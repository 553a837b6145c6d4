//! Where the supervisor's plans run (a step's plan at its start, a propulsion's re-plans):
//! inline (a step's in its first cycle, a re-plan in [`Supervisor::after_command`], once
//! the command is out) or on a worker thread under the normal scheduler, below every
//! `SCHED_FIFO` stage of the chain, so that a plan (one to four milliseconds) never
//! delays a tick.
//!
//! Either way a plan started from the estimate of `t` is used by the first cycle at or
//! past `t + plan_lead_s` (a re-plan: the next cycle when the lead is 0; a step's plan:
//! its own first cycle): that cycle takes its result, waiting for it if the worker has
//! not finished. What the supervisor does therefore depends on the estimates only, never
//! on how fast the worker ran, and a lockstep run gives the same records with either; in
//! real time the worker has the lead to finish before the cycle that needs it (a cycle
//! that must wait for it is late, as the cycle of an inline plan was).
//!
//! [`Supervisor::after_command`]: super::Supervisor::after_command

use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;

use float_shared::model::Model;
use float_shared::plan::{self, Plan};
use float_shared::scenario::{Settings, Step};
use float_shared::world::World;

/// One plan: the step (for a re-plan, its duration cut to what remains) planned from
/// `world` at `t`.
#[derive(Debug, Clone)]
pub(super) struct Job {
    /// The world the estimate of `t` describes.
    pub world: World,
    /// The time of that estimate, where the plan starts (s).
    pub t: f64,
    /// The step, with the time it has left.
    pub step: Step,
    /// The step's index in the scenario.
    pub index: usize,
}

impl Job {
    /// Plans the job with the FLOAT core. A panic of the planner is an error too, inline
    /// as on the worker, so that both go on the same way (a failed step, a kept plan).
    pub fn run(self, model: &Model, settings: &Settings) -> Result<Plan, String> {
        let plan = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            plan::run_from(
                model,
                settings,
                self.world,
                self.t,
                std::slice::from_ref(&self.step),
                self.index,
                &mut |_| {},
            )
        }));
        match plan {
            Ok(p) => p.map_err(|e| e.to_string()),
            Err(_) => Err("the planner panicked (see stderr)".into()),
        }
    }
}

/// A plan's result, with the number of the job it answers.
type Done = (u64, Result<Plan, String>);

/// Runs the plans (see the module's documentation).
pub(super) enum Replanner {
    /// On the supervisor's thread, when the job is given; its result is kept until taken.
    Inline(Option<Box<Done>>),
    /// On a worker thread, in the order given.
    Worker {
        /// The worker's jobs (dropped first on drop: the worker then ends).
        jobs: Option<Sender<(u64, Job)>>,
        /// The results, in the order of the jobs.
        done: Receiver<Done>,
        /// The worker.
        thread: Option<JoinHandle<()>>,
    },
}

impl Replanner {
    /// A worker thread with its own copy of the model and the settings. It leaves
    /// `SCHED_FIFO` (which it inherits from a real-time process) for the normal
    /// scheduler before its first job; where it cannot, it says so on stderr and runs
    /// at the process's priority.
    pub fn worker(model: Model, settings: Settings) -> std::io::Result<Self> {
        let (jobs, rx) = mpsc::channel::<(u64, Job)>();
        let (tx, done) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("plans".into())
            .spawn(move || {
                if let Err(e) = float_shared::rig::sys::set_normal() {
                    eprintln!("supervisor: the plan worker keeps the process's priority: {e}");
                }
                while let Ok(mut next) = rx.recv() {
                    // Only the newest job is waited for: the ones given up before it are
                    // skipped (`take` drops what it does not wait for).
                    while let Ok(newer) = rx.try_recv() {
                        next = newer;
                    }
                    let (id, job) = next;
                    if tx.send((id, job.run(&model, &settings))).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Self::Worker {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
        })
    }

    /// Starts job `id` (numbers rise with each job); inline, runs it now.
    pub fn give(&mut self, id: u64, job: Job, model: &Model, settings: &Settings) {
        match self {
            Self::Inline(kept) => *kept = Some(Box::new((id, job.run(model, settings)))),
            Self::Worker { jobs, .. } => {
                // A worker that is gone answers no job: `take` then says so.
                if let Some(j) = jobs.as_ref() {
                    let _ = j.send((id, job));
                }
            }
        }
    }

    /// The result of job `id`, waiting for it on a worker; the results of earlier jobs
    /// (given up on) are dropped on the way.
    pub fn take(&mut self, id: u64) -> Result<Plan, String> {
        match self {
            Self::Inline(kept) => match kept.take().map(|d| *d) {
                Some((i, r)) if i == id => r,
                _ => Err(format!("plan {id} was not run")),
            },
            Self::Worker { done, .. } => loop {
                match done.recv() {
                    Ok((i, r)) if i == id => return r,
                    Ok((i, _)) if i < id => continue,
                    Ok(_) | Err(_) => return Err("the plan worker is gone".into()),
                }
            },
        }
    }
}

impl Drop for Replanner {
    fn drop(&mut self) {
        if let Self::Worker { jobs, thread, .. } = self {
            jobs.take();
            if let Some(t) = thread.take() {
                let _ = t.join();
            }
        }
    }
}
