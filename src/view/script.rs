//! The viewer's inputs by name: the action each key is bound to (by
//! winit's `KeyCode` names, which scripts use too), and `--script` files,
//! one input a line, parsed and checked before any window opens. No
//! windowing crate is needed here.

use std::collections::VecDeque;
use std::path::Path;

use super::error::{Context, Result, ViewError};

macro_rules! bail {
    ($($t:tt)*) => { return Err(ViewError::new(format!($($t)*))) };
}

/// What a key or a script line asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Action {
    Forward,
    Back,
    Left,
    Right,
    Up,
    Down,
    Faster,
    Slower,
    NextCamera,
    PreviousCamera,
    Camera(usize),
    Play,
    Screenshot,
    ToggleMode,
    ToggleRenderer,
    Quit,
}

/// The action bound to a key, by winit's `KeyCode` name (what `--script` uses).
pub fn action(key: &str) -> Option<Action> {
    Some(match key {
        "KeyW" => Action::Forward,
        "KeyS" => Action::Back,
        "KeyA" => Action::Left,
        "KeyD" => Action::Right,
        "KeyE" => Action::Up,
        "KeyQ" => Action::Down,
        "ShiftLeft" | "ShiftRight" => Action::Faster,
        "ControlLeft" | "ControlRight" => Action::Slower,
        "ArrowRight" | "PageDown" => Action::NextCamera,
        "ArrowLeft" | "PageUp" => Action::PreviousCamera,
        "Space" => Action::Play,
        "F12" => Action::Screenshot,
        "Tab" => Action::ToggleMode,
        "KeyR" => Action::ToggleRenderer,
        "Escape" => Action::Quit,
        k => {
            let digit = k.strip_prefix("Digit")?.parse::<usize>().ok()?;
            Action::Camera(digit.checked_sub(1)?)
        }
    })
}

/// One scripted input.
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// Press (and for a movement key hold for the seconds given) a key.
    Key(Action, f64),
    Drag(f64, f64),
    Scroll(f64),
    DoubleClick(f64, f64),
    Camera(usize),
    Screenshot(String),
    Resize(u32, u32),
    Wait(usize),
}

/// Reads a script: one input per line (`key <KeyCode> [seconds held]`,
/// `drag <dx> <dy>`, `scroll <steps>`, `double-click <x> <y>`, `camera <index>`,
/// `screenshot <name>`, `resize <w> <h>`, `wait <frames>`, `quit`); a bad line
/// is named by file and number before any window opens.
pub fn parse_script(path: &Path) -> Result<VecDeque<Step>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut steps = VecDeque::new();
    for (i, line) in text.lines().enumerate() {
        let words: Vec<&str> = line.split_whitespace().collect();
        let err = || format!("{}:{}: '{}'", path.display(), i + 1, line.trim());
        let num = |k: usize| -> Result<f64> {
            let w = words
                .get(k)
                .with_context(|| format!("{}: a number is missing", err()))?;
            let v: f64 = w
                .parse()
                .with_context(|| format!("{}: '{w}' is not a number", err()))?;
            if !v.is_finite() {
                bail!("{}: '{w}' is not finite", err());
            }
            Ok(v)
        };
        let step = match words.first().copied() {
            None => continue,
            Some(w) if w.starts_with('#') => continue,
            Some("key") => {
                let name = words.get(1).with_context(|| format!("{}: no key named", err()))?;
                let a = action(name).with_context(|| {
                    format!("{}: no action is bound to key '{name}'", err())
                })?;
                Step::Key(a, if words.len() > 2 { num(2)? } else { 0.0 })
            }
            Some("drag") => Step::Drag(num(1)?, num(2)?),
            Some("scroll") => Step::Scroll(num(1)?),
            Some("double-click") => Step::DoubleClick(num(1)?, num(2)?),
            Some("camera") => Step::Camera(num(1)? as usize),
            Some("screenshot") => Step::Screenshot(
                words
                    .get(1)
                    .with_context(|| format!("{}: no file name", err()))?
                    .to_string(),
            ),
            Some("wait") => Step::Wait(num(1)? as usize),
            Some("resize") => {
                let (w, h) = (num(1)?, num(2)?);
                if w < 1.0 || h < 1.0 {
                    bail!("{}: a window is at least 1x1", err());
                }
                Step::Resize(w as u32, h as u32)
            }
            Some("quit") => Step::Key(Action::Quit, 0.0),
            Some(w) => bail!(
                "{}: unknown command '{w}' (key, drag, scroll, double-click, camera, screenshot, resize, wait, quit)",
                err()
            ),
        };
        steps.push_back(step);
    }
    Ok(steps)
}
