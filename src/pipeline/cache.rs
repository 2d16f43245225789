//! The stage cache: one resume rule for every stage.
//!
//! A stage writes its outputs into a folder through a [`StageCache`]. The
//! cache's journal (`<stage>.cache`) starts with the key of the run: the
//! FNV-1a hash of the stage's inputs and options as canonical JSON. Each
//! finished output appends one line with its size and content hash, after
//! the file itself was written atomically. A later run with the same key
//! reuses an output only where its line is there and the file on disk still
//! has that size and hash; a changed key, a missing or altered file, or a
//! line torn by a killed process means the output is computed again.
//! Appending a line per output keeps a long run's bookkeeping linear.
//! Before each write a `writing <name>` line names the file, so the
//! temporary a killed write leaves is known to be this stage's and is
//! removed when the cache is next opened.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::fileio::{write_atomically, FileError};
use crate::seeded::fnv1a_bytes;

/// Size and content hash of one finished output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Record {
    bytes: u64,
    hash: u64,
}

/// A stage's output folder and what in it is known to be finished.
#[derive(Debug)]
pub struct StageCache {
    dir: PathBuf,
    journal: PathBuf,
    key: u64,
    done: BTreeMap<String, Record>,
}

impl StageCache {
    /// Opens (creating) `dir` for stage `stage` run with `inputs` (every
    /// input identity and option that changes the outputs). Records of a run
    /// with other inputs are dropped.
    pub fn open(dir: &Path, stage: &str, inputs: &serde_json::Value) -> Result<Self, FileError> {
        std::fs::create_dir_all(dir).map_err(|e| FileError::io(dir, e))?;
        // serde_json's maps are sorted, so the text is canonical.
        let canonical = inputs.to_string();
        let key = fnv1a_bytes(canonical.as_bytes());
        let journal = dir.join(format!("{stage}.cache"));
        let mut done = BTreeMap::new();
        let mut same_key = false;
        if let Ok(text) = std::fs::read_to_string(&journal) {
            // Whatever the key, the files this journal names are the stage's.
            let named: Vec<String> = text.lines().filter_map(named_output).collect();
            let journal_name = format!("{stage}.cache");
            crate::fileio::remove_dead_temporaries(dir, &named, &[journal_name.as_str()]);
            let mut lines = text.lines();
            same_key = lines
                .next()
                .and_then(|l| l.strip_prefix("key "))
                .and_then(|l| l.split_whitespace().next())
                .is_some_and(|k| k == format!("{key:016x}"));
            if same_key && text.ends_with('\n') {
                done.extend(lines.filter_map(parse_record));
            } else if same_key {
                // A torn last line is not a record; the complete ones are.
                let complete: Vec<&str> = lines.collect();
                let n = complete.len().saturating_sub(1);
                done.extend(complete[..n].iter().copied().filter_map(parse_record));
            }
        }
        let cache = Self {
            dir: dir.to_path_buf(),
            journal,
            key,
            done,
        };
        if !same_key {
            cache.rewrite_journal(&canonical)?;
        }
        Ok(cache)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The path of output `name`.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The run's key (hash of its inputs and options).
    pub fn key(&self) -> u64 {
        self.key
    }

    /// Whether output `name` was finished by a run with these inputs and is
    /// still on disk unchanged (size and content hash).
    pub fn reusable(&self, name: &str) -> bool {
        self.read(name).is_some()
    }

    /// The bytes of output `name` if it is [`reusable`](Self::reusable).
    pub fn read(&self, name: &str) -> Option<Vec<u8>> {
        let record = self.done.get(name)?;
        let path = self.path(name);
        if std::fs::metadata(&path).ok()?.len() != record.bytes {
            return None;
        }
        let bytes = std::fs::read(&path).ok()?;
        (fnv1a_bytes(&bytes) == record.hash).then_some(bytes)
    }

    /// Writes output `name` atomically and records it as finished.
    pub fn write(&mut self, name: &str, bytes: &[u8]) -> Result<(), FileError> {
        assert!(
            !name.contains(char::is_whitespace) && !name.is_empty(),
            "output names have no spaces: {name:?}"
        );
        // Named before the write starts (no sync: a killed process's page
        // cache survives it), so a cut write's temporary can be cleared.
        self.append(&format!("writing {name}\n"), false)?;
        write_atomically(&self.path(name), bytes)?;
        let record = Record {
            bytes: bytes.len() as u64,
            hash: fnv1a_bytes(bytes),
        };
        self.append(
            &format!("done {} {:016x} {name}\n", record.bytes, record.hash),
            true,
        )?;
        self.done.insert(name.to_string(), record);
        Ok(())
    }

    fn append(&self, line: &str, sync: bool) -> Result<(), FileError> {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.journal)
            .map_err(|e| FileError::io(&self.journal, e))?;
        f.write_all(line.as_bytes())
            .and_then(|_| if sync { f.sync_data() } else { Ok(()) })
            .map_err(|e| FileError::io(&self.journal, e))
    }

    /// Forgets every finished output (`--overwrite`): all are recomputed.
    pub fn invalidate(&mut self, inputs: &serde_json::Value) -> Result<(), FileError> {
        self.done.clear();
        self.rewrite_journal(&inputs.to_string())
    }

    fn rewrite_journal(&self, canonical: &str) -> Result<(), FileError> {
        write_atomically(
            &self.journal,
            format!("key {:016x} {canonical}\n", self.key).as_bytes(),
        )
    }
}

/// The output a `writing` or `done` line names.
fn named_output(line: &str) -> Option<String> {
    if let Some(name) = line.strip_prefix("writing ") {
        return Some(name.trim().to_string());
    }
    parse_record(line).map(|(name, _)| name)
}

fn parse_record(line: &str) -> Option<(String, Record)> {
    let mut w = line.splitn(4, ' ');
    (w.next()? == "done").then_some(())?;
    let bytes = w.next()?.parse().ok()?;
    let hash = u64::from_str_radix(w.next()?, 16).ok()?;
    let name = w.next()?.to_string();
    Some((name, Record { bytes, hash }))
}

/// What identifies an input file in a stage's key without reading it all:
/// its canonical path, size and modification time (as make and cargo do), so
/// a checkpoint replaced in place, even by one of the same size, is a new input.
pub fn file_identity(path: &Path) -> serde_json::Value {
    let meta = std::fs::metadata(path).ok();
    let modified = meta
        .as_ref()
        .and_then(|m| m.modified().ok())
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos().to_string());
    serde_json::json!({
        "path": path.canonicalize().unwrap_or(path.to_path_buf()),
        "bytes": meta.map(|m| m.len()),
        "modified_ns": modified,
    })
}
