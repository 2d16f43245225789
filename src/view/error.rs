//! What the viewer's window reports when it fails: a message that says why
//! and what to do, from any error it meets on the way.

/// The viewer failed: the message says why and what to do.
#[derive(Debug)]
pub struct ViewError(String);

impl std::fmt::Display for ViewError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl<E: std::error::Error> From<E> for ViewError {
    fn from(e: E) -> Self {
        Self(e.to_string())
    }
}

/// The viewer's results.
pub type Result<T> = std::result::Result<T, ViewError>;

impl ViewError {
    /// An error with this message.
    pub fn new(msg: String) -> Self {
        Self(msg)
    }
}

/// What a failure was doing, as a message's prefix.
pub(crate) trait Context<T> {
    fn context(self, what: &str) -> Result<T>;
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T>;
}

impl<T, E: std::fmt::Display> Context<T> for std::result::Result<T, E> {
    fn context(self, what: &str) -> Result<T> {
        self.map_err(|e| ViewError(format!("{what}: {e}")))
    }
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.map_err(|e| ViewError(format!("{}: {e}", what())))
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: &str) -> Result<T> {
        self.ok_or_else(|| ViewError(what.to_string()))
    }
    fn with_context(self, what: impl FnOnce() -> String) -> Result<T> {
        self.ok_or_else(|| ViewError(what()))
    }
}
