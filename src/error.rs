//! Errors of the planetmill core.

/// Everything that can go wrong in the core; the binding maps each variant to a Python exception.
#[derive(Clone, Debug, thiserror::Error)]
pub enum Error {
    /// A setting is outside its allowed range.
    #[error("invalid config: {field} = {value}: {allowed}")]
    Config {
        /// Name of the setting, as in the config file.
        field: String,
        /// The value given.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The integration blew up.
    #[error("simulation became unstable {}, ball {ball}: {what}", when(*.step, *.time, *.settle))]
    Unstable {
        /// Step count since the start of milling (negative during the settle phase).
        step: i64,
        /// Milling time at the failure [s] (negative during the settle phase).
        time: f64,
        /// During the settle: the steps it had made and its time so far [s], as the message
        /// counts them (a user never sees the negative clock).
        settle: Option<(u64, f64)>,
        /// Index of the offending ball.
        ball: usize,
        /// What was seen and the likely cause.
        what: String,
    },
    /// A saved state could not be restored.
    #[error("invalid state: {0}")]
    State(String),
}

/// When a run became unstable, in the words of its phase.
fn when(step: i64, time: f64, settle: Option<(u64, f64)>) -> String {
    match settle {
        Some((k, t)) => format!("during the settle at its step {k} ({t:.6e} s into the settle, before milling)"),
        None => format!("at step {step} (t = {time:.6e} s)"),
    }
}

impl Error {
    /// Shorthand for a [`Error::Config`].
    pub fn config(field: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        Error::Config { field: field.to_string(), value: value.to_string(), allowed: allowed.to_string() }
    }
}

/// Result with the crate's error.
pub type Result<T> = std::result::Result<T, Error>;
