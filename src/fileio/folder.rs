//! A command's output folder: what the command may write, overwrite and
//! delete there.
//!
//! The rule every command keeps: it deletes or overwrites only what it
//! wrote there itself. Each output folder carries a journal ([`JOURNAL`])
//! that names the command and lists, one relative path a line, every file
//! the command was about to write; a path is appended *before* its file is
//! created, so a killed run's files are listed too. A non-empty folder
//! without this command's journal is refused (naming what is in the way)
//! unless the user says `--overwrite`; a file in the way that the journal
//! does not list is refused the same way; and at the end of a run the
//! files an earlier run listed but this one did not write are removed,
//! so no stale output (another run's `splats.ply`, frames a shorter run no
//! longer has) is left beside the new ones. A lock file refuses a second
//! process on a folder that one is writing.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::{resolved, FileError};

/// The journal of a command's outputs in its folder.
pub const JOURNAL: &str = ".splatting-tapir.cache";
/// Held while a command writes the folder: its process id.
const LOCK: &str = ".splatting-tapir.lock";

/// A command's output folder, checked before any work is done so that a bad
/// location fails at once and never after a long stage. If this command
/// created it and fails before writing anything into it, the folder is
/// removed again (dropped without [`OutputFolder::finish`]).
#[derive(Debug)]
pub struct OutputFolder {
    path: PathBuf,
    command: &'static str,
    overwrite: bool,
    created: bool,
    finished: bool,
    /// Listed by an earlier run of this command (and by this one so far).
    previous: BTreeSet<String>,
    /// Claimed by this run.
    current: BTreeSet<String>,
    journal: std::fs::File,
}

impl OutputFolder {
    /// Makes `out` ready to receive the outputs of `command`: refuses an
    /// `out` that is a file, that is the folder of frames being read or lies
    /// inside it or contains it (outputs would overwrite the frames, or a
    /// later run would read them as frames), or that is the folder of a
    /// single input image; refuses a non-empty folder that `command` did not
    /// make unless `overwrite`; refuses a folder another process is writing;
    /// creates it and checks that a file can be written in it.
    pub fn open(
        out: &Path,
        input: Option<&Path>,
        command: &'static str,
        overwrite: bool,
    ) -> Result<Self, FileError> {
        check_location(out, input)?;
        let created = !out.exists();
        std::fs::create_dir_all(out).map_err(|e| FileError::io(out, e))?;
        let probe = out.join(format!(".write-test-{}", std::process::id()));
        std::fs::write(&probe, b"").map_err(|e| {
            FileError::invalid(out, format!("the output folder is not writable ({e})"))
        })?;
        std::fs::remove_file(&probe).map_err(|e| FileError::io(&probe, e))?;
        take_lock(out)?;
        let journal_path = out.join(JOURNAL);
        let listed = read_journal(&journal_path);
        let previous = match listed {
            Some((c, files)) if c == command => files,
            other => {
                // The journal, the lock, and what a process killed while
                // opening the folder leaves (a write probe, the journal's
                // temporary) are the command's own.
                let foreign: Vec<String> = entries(out)
                    .into_iter()
                    .filter(|n| {
                        !n.starts_with(".splatting-tapir") && !n.starts_with(".write-test-")
                    })
                    .collect();
                if !foreign.is_empty() && !overwrite {
                    release_lock(out);
                    let shown: Vec<&str> = foreign.iter().take(4).map(String::as_str).collect();
                    let more = foreign.len().saturating_sub(shown.len());
                    let by = match other {
                        Some((c, _)) => format!("it holds the outputs of `{c}`"),
                        None => format!("`{command}` did not make it"),
                    };
                    return Err(FileError::invalid(
                        out,
                        format!(
                            "the output folder is not empty and {by} ({}{}): choose a new or \
                             empty folder, or give --overwrite to write into it (files of the \
                             same name are replaced; nothing else is deleted)",
                            shown.join(", "),
                            if more > 0 {
                                format!(" and {more} more")
                            } else {
                                String::new()
                            }
                        ),
                    ));
                }
                // Files another command listed are not this one's to delete.
                let header = format!("# {command}\n");
                super::write_atomically(&journal_path, header.as_bytes())?;
                BTreeSet::new()
            }
        };
        remove_dead_temporaries(out, &previous, &[JOURNAL]);
        let journal = std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(&journal_path)
            .map_err(|e| FileError::io(&journal_path, e))?;
        Ok(Self {
            path: out.to_path_buf(),
            command,
            overwrite,
            created,
            finished: false,
            previous,
            current: BTreeSet::new(),
            journal,
        })
    }

    /// The folder's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the user allowed writing over files this command did not write.
    pub fn overwrite(&self) -> bool {
        self.overwrite
    }

    /// The paths claimed by this run so far, sorted.
    pub fn claimed(&self) -> Vec<String> {
        self.current.iter().cloned().collect()
    }

    /// Claims `rel` (a path relative to the folder, `/`-separated) for this
    /// run before it is written, and returns its full path (its parent
    /// folders created). Refused when a file of that name is there that
    /// this command did not write, unless the user gave `--overwrite`.
    pub fn claim(&mut self, rel: &str) -> Result<PathBuf, FileError> {
        let path = self.path.join(rel);
        // Names can come from the user's files (a COLMAP model's image
        // names): none may write outside the folder.
        if !safe_relative(rel) {
            return Err(FileError::invalid(
                &path,
                "is not a path inside the output folder (absolute, or through ..)",
            ));
        }
        if self.current.contains(rel) {
            return Ok(path);
        }
        if path.exists() && !self.previous.contains(rel) && !self.overwrite {
            return Err(FileError::invalid(
                &path,
                format!(
                    "is in the way: `{}` did not write it (its journal {} does not list it); \
                     move it away, choose another output folder, or give --overwrite",
                    self.command, JOURNAL
                ),
            ));
        }
        let journal = self.path.join(JOURNAL);
        self.journal
            .write_all(format!("{rel}\n").as_bytes())
            .map_err(|e| FileError::io(&journal, e))?;
        self.current.insert(rel.to_string());
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| FileError::io(parent, e))?;
        }
        Ok(path)
    }

    /// The command succeeded: the files an earlier run of it listed that
    /// this run did not write are removed (with the folders they leave
    /// empty), the journal is rewritten to this run's files, and the lock
    /// released. Returns the removed paths, relative to the folder.
    pub fn finish(mut self) -> Result<Vec<String>, FileError> {
        let stale: Vec<String> = self.previous.difference(&self.current).cloned().collect();
        let mut removed = Vec::new();
        for rel in &stale {
            let path = self.path.join(rel);
            match std::fs::remove_file(&path) {
                Ok(()) => removed.push(rel.clone()),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(FileError::io(&path, e)),
            }
            // Folders the removal emptied (never the output folder itself);
            // remove_dir refuses any that still hold something.
            let mut dir = path.parent();
            while let Some(d) = dir.filter(|d| *d != self.path && d.starts_with(&self.path)) {
                if std::fs::remove_dir(d).is_err() {
                    break;
                }
                dir = d.parent();
            }
        }
        let mut text = format!("# {}\n", self.command);
        for rel in &self.current {
            text.push_str(rel);
            text.push('\n');
        }
        super::write_atomically(&self.path.join(JOURNAL), text.as_bytes())?;
        self.finished = true;
        release_lock(&self.path);
        Ok(removed)
    }
}

impl Drop for OutputFolder {
    fn drop(&mut self) {
        if self.finished {
            return;
        }
        release_lock(&self.path);
        // Nothing was written: the folder goes as it came. Stage caches are
        // written without a claim, so emptiness is what the folder holds,
        // not what was claimed: a run that failed after caching its tracks
        // keeps its journal, and the re-run recognises its own folder.
        let own = |n: &String| n.starts_with(".splatting-tapir") || n.starts_with(".write-test-");
        if self.created && self.current.is_empty() && entries(&self.path).iter().all(own) {
            let _ = std::fs::remove_file(self.path.join(JOURNAL));
            let _ = std::fs::remove_dir(&self.path);
        }
    }
}

/// Removes what killed runs left half-written beside the files `listed`
/// (paths relative to `root`) and beside `root`'s own bookkeeping files
/// `own` (`<file>.tmp<pid>` of an atomic write, `<file>.partial<pid>.mp4`
/// of a video): only temporaries of those files whose process is gone, so
/// nothing a command did not write, and nothing a live process is
/// writing, is touched.
pub(crate) fn remove_dead_temporaries<'a>(
    root: &Path,
    listed: impl IntoIterator<Item = &'a String>,
    own: &[&str],
) {
    let mut by_folder: std::collections::BTreeMap<&str, BTreeSet<&str>> = Default::default();
    // Stage journals are read here too: the same guard as the folder's own.
    for rel in listed.into_iter().filter(|r| safe_relative(r)) {
        let (folder, name) = rel.rsplit_once('/').unwrap_or(("", rel.as_str()));
        by_folder.entry(folder).or_default().insert(name);
    }
    by_folder.entry("").or_default().extend(own.iter().copied());
    for (folder, names) in by_folder {
        let dir = root.join(folder);
        for entry in entries(&dir) {
            let Some((base, pid)) = temporary_of(&entry) else {
                continue;
            };
            if names.contains(base) && pid != std::process::id() && !alive(pid) {
                let _ = std::fs::remove_file(dir.join(&entry));
            }
        }
    }
}

/// The file a temporary stands in for and the process writing it, for the
/// names [`super::replace_file`] and the video writer give their
/// temporaries.
fn temporary_of(name: &str) -> Option<(&str, u32)> {
    let (base, pid) = match name
        .strip_suffix(".mp4")
        .and_then(|n| n.rsplit_once(".partial"))
    {
        Some(split) => split,
        None => name.rsplit_once(".tmp")?,
    };
    let pid = (!pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
        .then(|| pid.parse().ok())??;
    Some((base, pid))
}

/// The names in `dir`, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|r| {
            r.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// The command and paths a journal lists; a torn last line (a killed
/// process) is dropped.
fn read_journal(path: &Path) -> Option<(String, BTreeSet<String>)> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut lines: Vec<&str> = text.lines().collect();
    if !text.ends_with('\n') {
        lines.pop();
    }
    let command = lines.first()?.strip_prefix("# ")?.trim().to_string();
    let files = lines[1..]
        .iter()
        .map(|l| l.trim())
        .filter(|l| !l.is_empty() && !l.starts_with('#') && safe_relative(l))
        .map(str::to_string)
        .collect();
    Some((command, files))
}

/// A journal line names a file inside the folder: never an absolute path
/// or one that climbs out of it (a damaged or hand-edited journal must not
/// make a command delete elsewhere).
pub(crate) fn safe_relative(rel: &str) -> bool {
    let p = Path::new(rel);
    p.components()
        .all(|c| matches!(c, std::path::Component::Normal(_)))
}

/// Takes the folder's lock, refusing while another live process holds it;
/// a lock left by a killed process is taken over.
fn take_lock(out: &Path) -> Result<(), FileError> {
    let lock = out.join(LOCK);
    for _ in 0..2 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(mut f) => {
                return f
                    .write_all(std::process::id().to_string().as_bytes())
                    .map_err(|e| FileError::io(&lock, e));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder = std::fs::read_to_string(&lock)
                    .ok()
                    .and_then(|s| s.trim().parse::<u32>().ok());
                match holder {
                    Some(pid) if pid != std::process::id() && alive(pid) => {
                        return Err(FileError::invalid(
                            out,
                            format!(
                                "another splatting-tapir (process {pid}) is writing this folder: \
                                 wait for it to finish, or choose another output folder"
                            ),
                        ));
                    }
                    // Dead, unreadable or our own: stale.
                    _ => {
                        let _ = std::fs::remove_file(&lock);
                    }
                }
            }
            Err(e) => return Err(FileError::io(&lock, e)),
        }
    }
    Err(FileError::invalid(
        &lock,
        "could not take the folder's lock: remove it if no splatting-tapir is running",
    ))
}

fn release_lock(out: &Path) {
    let lock = out.join(LOCK);
    let ours =
        std::fs::read_to_string(&lock).is_ok_and(|s| s.trim() == std::process::id().to_string());
    if ours {
        let _ = std::fs::remove_file(lock);
    }
}

/// Whether process `pid` is running (Linux: its /proc entry, a zombie
/// counted as gone).
fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit_once(") ")
            .is_some_and(|(_, rest)| rest.starts_with('Z') || rest.starts_with('X')),
        // No /proc (not Linux): assume the lock is held.
        Err(_) => !Path::new("/proc/self").exists(),
    }
}

/// The location checks: not a file, not overlapping the input.
fn check_location(out: &Path, input: Option<&Path>) -> Result<(), FileError> {
    if out.exists() && !out.is_dir() {
        return Err(FileError::invalid(
            out,
            "the output location is a file: name a folder (it is created if missing)",
        ));
    }
    let Some(input) = input else {
        return Ok(());
    };
    let (out_c, in_c) = (resolved(out), resolved(input));
    if input.is_dir() {
        if out_c.starts_with(&in_c) || in_c.starts_with(&out_c) {
            return Err(FileError::invalid(
                out,
                format!(
                    "the output folder overlaps the input {}: outputs would overwrite or mix with \
                     its files; choose a folder outside it (e.g. beside it)",
                    input.display()
                ),
            ));
        }
    } else if input.is_file() && crate::frames::is_image(input) {
        if let Some(parent) = input.parent() {
            if out_c == resolved(parent) {
                return Err(FileError::invalid(
                    out,
                    format!(
                        "the output folder is the input image's folder: its outputs \
                         (<stem>.png, ...) could overwrite {}; choose another folder",
                        input.display()
                    ),
                ));
            }
        }
    }
    Ok(())
}
