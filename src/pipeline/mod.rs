//! What joins the stages: the stage cache every stage resumes through, the
//! run's input ([`input`]), the tracks and depth stages over a whole video
//! ([`tracks`], [`depth`]), lifting and SIM-Sync ([`poses`]), the splats
//! ([`splats`]), the files a run writes ([`outputs`]) and what it reports
//! ([`report`]); [`run`] calls them in order.

pub mod cache;
pub mod clip;
pub mod demo;
pub mod depth;
pub mod features;
pub mod input;
pub mod outputs;
pub mod poses;
pub mod render;
pub mod report;
pub mod run;
pub mod scene;
pub mod scores;
pub mod splats;
pub mod tracks;

pub use cache::{file_identity, StageCache};

/// A stage failed; the message names the stage and what to do.
#[derive(Debug, thiserror::Error)]
#[error("{stage}: {msg}")]
pub struct PipelineError {
    /// The stage.
    pub stage: &'static str,
    /// What went wrong.
    pub msg: String,
}

/// A [`PipelineError`] of `stage` from a message.
pub(crate) fn err(stage: &'static str) -> impl Fn(String) -> PipelineError {
    move |msg| PipelineError { stage, msg }
}

/// A progress callback over `total` units (`done` after each) that logs a
/// line at each tenth of the way and at the end, with the rate and the time
/// left: long renders say where they are, in a terminal or a log file.
pub fn tenths<'a>(
    label: &'a str,
    unit: &'a str,
    total: usize,
    log: &'a mut dyn FnMut(&str),
) -> impl FnMut(usize) + 'a {
    let started = std::time::Instant::now();
    let every = total.div_ceil(10).max(1);
    move |done| {
        if done % every == 0 || done == total {
            let rate = done as f64 / started.elapsed().as_secs_f64().max(1e-9);
            let left = total.saturating_sub(done) as f64 / rate.max(1e-9);
            log(&format!(
                "{label}: {done}/{total} {unit}, {rate:.1} {unit}/s, {left:.0} s left"
            ));
        }
    }
}
