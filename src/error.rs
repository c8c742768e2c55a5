//! The crate's one error type. Every variant that comes from user input names the file (or
//! the object) and the field, so a one-line message tells the user what to fix.

use std::path::PathBuf;

/// Everything certipose can fail with.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read, written or renamed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A file was read but its content is malformed: `field` says where.
    #[error("{path}: {field}: {message}")]
    Parse {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// A PNG could not be decoded.
    #[error("{path}: cannot decode image: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// A value that parsed fine is unusable (NaN, out of range, inconsistent sizes, ...).
    /// `what` names the object (a file, a model, an instance) and `field` the value.
    #[error("{what}: {field}: {message}")]
    Invalid {
        what: String,
        field: String,
        message: String,
    },
    /// No GPU adapter matched the request.
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    /// A request exceeds what the adapter allows.
    #[error("{what}: requested {requested}, the adapter allows at most {max}")]
    Limit {
        what: &'static str,
        requested: u64,
        max: u64,
    },
    /// The GPU reported an error (device lost, validation, out of memory, ...).
    #[error("GPU: {0}")]
    Gpu(String),
    /// A shader failed to parse or validate.
    #[error("shader {name}: {message}")]
    Shader { name: String, message: String },
}

/// `s` with its line breaks escaped (`\n`, `\r`): an error is one line (docs/ARCHITECTURE.md
/// §20) even when it quotes the input, as serde's messages do (`unknown field "a\nb"`).
fn one_line(s: String) -> String {
    if s.contains(['\n', '\r']) {
        s.replace('\n', "\\n").replace('\r', "\\r")
    } else {
        s
    }
}

/// Shorthand used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An [`Error::Invalid`] with owned strings.
    pub fn invalid(
        what: impl Into<String>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            what: what.into(),
            field: one_line(field.into()),
            message: one_line(message.into()),
        }
    }

    /// An [`Error::Parse`] with owned strings.
    pub fn parse(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Parse {
            path: path.into(),
            field: one_line(field.into()),
            message: one_line(message.into()),
        }
    }

    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// The variant of `all` whose `name` is `s`; the error names `what` and lists every name (the
/// `FromStr` of the enums the command line and Python spell by name).
pub fn from_name<T: Copy>(
    s: &str,
    all: &[T],
    name: impl Fn(&T) -> &'static str,
    what: &str,
) -> std::result::Result<T, String> {
    all.iter().copied().find(|v| name(v) == s).ok_or_else(|| {
        let names: Vec<String> = all.iter().map(|v| format!("{:?}", name(v))).collect();
        format!(
            "unknown {what} {s:?} (expected one of {})",
            names.join(", ")
        )
    })
}

/// One checked numeric parameter: its name, value, whether it is in range, and the allowed
/// range in words (`"> 0"`, `"in [0, 1]"`).
pub type RangeCheck = (&'static str, f32, bool, &'static str);

/// Parameter sets whose numeric fields have allowed ranges: `validate` (of `--config` and
/// Python alike) checks them, and the Python binding names a field's range when a value
/// cannot even be read (NaN, ∞).
pub trait Ranged {
    /// Every checked field of `self`.
    fn ranges(&self) -> Vec<RangeCheck>;

    /// The allowed range of `field`, if it is checked.
    fn allowed(&self, field: &str) -> Option<&'static str> {
        self.ranges()
            .into_iter()
            .find(|r| r.0 == field)
            .map(|r| r.3)
    }
}

/// `Err(Error::Invalid)` naming the first check that is out of range or not finite, with
/// its allowed range.
pub fn check_ranges(what: &str, checks: &[RangeCheck]) -> Result<()> {
    for &(field, value, ok, allowed) in checks {
        if !ok || !value.is_finite() {
            return Err(Error::invalid(
                what,
                field,
                format!("{value} is out of range (allowed: finite, {allowed})"),
            ));
        }
    }
    Ok(())
}
