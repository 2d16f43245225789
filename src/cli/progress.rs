//! Progress of long work on stderr: a bar on a terminal, and where stderr
//! is a file or a pipe (CI, `2> log`) a line every tenth of the way, so a
//! log shows the run moving without a bar's control characters.

use std::io::IsTerminal;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use splatting_tapir::splat::fit::FitEvent;

/// Progress of a splat training run.
pub struct StepProgress {
    bar: Option<ProgressBar>,
    total: usize,
    every: usize,
    started: Instant,
    first: usize,
    loss: Option<f64>,
}

impl StepProgress {
    /// Progress over `total` steps.
    pub fn new(total: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            ProgressBar::new(total as u64).with_style(
                ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} steps, {elapsed} (eta {eta}) {msg}",
                )
                .expect("valid template"),
            )
        });
        Self {
            bar,
            total,
            every: total.div_ceil(10).max(1),
            started: Instant::now(),
            first: 0,
            loss: None,
        }
    }

    /// Shows one event of the run.
    pub fn event(&mut self, e: FitEvent) {
        match e {
            FitEvent::Resumed { step, splats } => {
                self.first = step;
                let line = if step >= self.total {
                    format!("resuming at step {step} with {splats} splats: the checkpoint has every step asked for")
                } else {
                    format!("resuming at step {step} with {splats} splats")
                };
                match &self.bar {
                    Some(bar) => {
                        bar.println(line);
                        bar.set_position(step as u64);
                    }
                    None => eprintln!("{line}"),
                }
            }
            FitEvent::Step(s) => {
                if s.loss.is_some() {
                    self.loss = s.loss;
                }
                let rate =
                    (s.step - self.first) as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
                let left = (self.total - s.step.min(self.total)) as f64 / rate.max(1e-9);
                let loss = self
                    .loss
                    .map(|l| format!("loss {l:.4}, "))
                    .unwrap_or_default();
                match &self.bar {
                    Some(bar) => {
                        bar.set_position(s.step as u64);
                        bar.set_message(format!("{loss}{} splats, {rate:.1} steps/s", s.splats));
                    }
                    None if s.step % self.every == 0 || s.step == self.total => eprintln!(
                        "splats: step {}/{}, {loss}{} splats, {rate:.2} steps/s, {left:.0} s left",
                        s.step, self.total, s.splats
                    ),
                    None => {}
                }
            }
            FitEvent::Saved { .. } => {}
        }
    }

    /// Clears the bar.
    pub fn finish(self) {
        if let Some(bar) = self.bar {
            bar.finish_and_clear();
        }
    }
}
