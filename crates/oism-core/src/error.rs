//! One error type for the whole of oism; the Python bindings map each variant to one exception class.
use alloc::string::String;
use core::fmt;

/// Everything that can go wrong in oism. Each variant is one Python exception class.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// An argument has the wrong dimensions (`oism.ShapeError`, also a `ValueError`).
    Shape {
        /// The argument's name.
        name: String,
        /// What was expected, e.g. `"3x3"`.
        expected: String,
        /// What was given.
        got: String,
    },
    /// An argument has a bad value: NaN, a negative bound, a non-PD weight (`oism.ValueError`).
    Value {
        /// The argument's name.
        name: String,
        /// What is wrong with it.
        message: String,
    },
    /// An assumption of the method fails: `"A1"`, `"A4"` or `"A5"` (`oism.AssumptionError`).
    Assumption {
        /// Which assumption.
        assumption: &'static str,
        /// What failed and why.
        message: String,
    },
    /// A solver failed (`oism.DesignError`).
    Design {
        /// What failed, with the solver's status.
        message: String,
    },
    /// The closed loop diverged (`oism.DivergenceError`).
    Divergence {
        /// Time of the failing sample.
        t: f64,
        /// Sample index.
        step: usize,
        /// Plant index (0-based) whose quantity diverged, or `usize::MAX` when not plant-specific.
        plant: usize,
        /// The quantity: `"x"`, `"x_hat"`, `"u"`, `"s"`, ...
        quantity: String,
        /// Its norm (may be NaN or Inf).
        value: f64,
    },
    /// The work was cancelled by its interrupt check (Ctrl-C in Python: the bindings re-raise
    /// the `KeyboardInterrupt` itself), or a Python callable inside it raised a `BaseException`
    /// that is not an `Exception` (`KeyboardInterrupt`, `SystemExit`), which propagates as
    /// itself. Nothing the interrupted call would have returned or written is kept.
    Interrupted,
}

/// `Result` with [`Error`].
pub type Result<T> = core::result::Result<T, Error>;

impl Error {
    /// A shape error.
    pub fn shape(name: &str, expected: impl fmt::Display, got: impl fmt::Display) -> Self {
        use alloc::string::ToString;
        Error::Shape {
            name: name.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }
    /// A value error.
    pub fn value(name: &str, message: impl Into<String>) -> Self {
        Error::Value {
            name: name.into(),
            message: message.into(),
        }
    }
    /// A design (solver) error.
    pub fn design(message: impl Into<String>) -> Self {
        Error::Design {
            message: message.into(),
        }
    }
    /// The variant's name (`"ShapeError"`, ...).
    #[deprecated(
        note = "match the variants instead; the Python classes are mapped in oism-py (errors.rs)"
    )]
    pub fn kind(&self) -> &'static str {
        match self {
            Error::Shape { .. } => "ShapeError",
            Error::Value { .. } => "ValueError",
            Error::Assumption { .. } => "AssumptionError",
            Error::Design { .. } => "DesignError",
            Error::Divergence { .. } => "DivergenceError",
            Error::Interrupted => "Interrupted",
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Shape {
                name,
                expected,
                got,
            } => write!(f, "`{name}` has shape {got}, expected {expected}"),
            Error::Value { name, message } => write!(f, "`{name}`: {message}"),
            Error::Assumption {
                assumption,
                message,
            } => write!(f, "assumption {assumption} fails: {message}"),
            Error::Design { message } => write!(f, "design failed: {message}"),
            Error::Interrupted => write!(f, "interrupted"),
            Error::Divergence {
                t,
                step,
                plant,
                quantity,
                value,
            } => {
                if *plant == usize::MAX {
                    write!(
                        f,
                        "the loop diverged at t = {t} (step {step}): |{quantity}| = {value}"
                    )
                } else {
                    write!(f, "the loop diverged at t = {t} (step {step}): |{quantity}| of plant {plant} = {value}")
                }
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Error {}

/// Checks that every entry is finite.
pub fn check_finite(name: &str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::value(
            name,
            alloc::format!("entry {i} is {} (must be finite)", v[i]),
        )),
    }
}
