//! Error types. Each variant says who is to blame (image-png's split): the caller's mesh
//! (`Input`), the caller's settings (`Config`), the bytes of a `.dms` stream (`Format`), or a
//! resource limit the caller set (`LimitsExceeded`).

use std::fmt;
use std::path::PathBuf;

/// Everything `dms-core` can fail with.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The input mesh sequence is invalid or could not be read.
    #[error("invalid input sequence: {0}")]
    Input(InputError),
    /// The encoder configuration is invalid.
    #[error("invalid encoder config: {0}")]
    Config(ConfigError),
    /// The `.dms` bytes are malformed.
    #[error("malformed .dms data: {0}")]
    Format(FormatError),
    /// The stream was written by a newer major version of the format.
    #[error("unsupported .dms version {found} (this build reads up to {max})")]
    UnsupportedVersion { found: u16, max: u16 },
    /// Decoding would exceed a caller-set [`crate::Limits`] bound.
    #[error("limit exceeded: {what} ({value} > {limit})")]
    LimitsExceeded { what: &'static str, value: u64, limit: u64 },
    /// Writing the encoded file, or the encoder's scratch file, failed ([`crate::encode_to`]).
    #[error("writing the encoded file: {0}")]
    Output(std::io::Error),
}

// The inner error is part of the message, so it is not also exposed as `source()` (which would
// make `anyhow`'s `{:#}` print it twice).
impl From<InputError> for Error {
    fn from(e: InputError) -> Self {
        Error::Input(e)
    }
}
impl From<ConfigError> for Error {
    fn from(e: ConfigError) -> Self {
        Error::Config(e)
    }
}
impl From<FormatError> for Error {
    fn from(e: FormatError) -> Self {
        Error::Format(e)
    }
}

/// Where in the input a problem was found. Every field is optional: a problem in a PC2 file
/// has a frame but no line, a problem with connectivity has a line but no frame.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Location {
    pub file: Option<PathBuf>,
    pub line: Option<usize>,
    pub frame: Option<usize>,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut sep = "";
        if let Some(file) = &self.file {
            write!(f, "{}", file.display())?;
            sep = ":";
        }
        if let Some(line) = self.line {
            write!(f, "{sep}{line}")?;
            sep = ": ";
        } else if !sep.is_empty() {
            sep = ": ";
        }
        if let Some(frame) = self.frame {
            write!(f, "{sep}frame {frame}")?;
            sep = ": ";
        }
        if !sep.is_empty() {
            write!(f, ": ")?;
        }
        Ok(())
    }
}

/// A problem with the input sequence, with the place it was found.
#[derive(Debug, thiserror::Error)]
#[error("{location}{kind}")]
pub struct InputError {
    pub location: Location,
    pub kind: InputErrorKind,
}

/// What is wrong with an input sequence. Frames and faces are numbered from 0.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputErrorKind {
    #[error("no frames (expected at least 1)")]
    NoFrames,
    #[error("no vertices")]
    NoVertices,
    #[error("{found} vertices, but frame 0 has {expected}")]
    VertexCountMismatch { expected: usize, found: usize },
    #[error("{found} faces, but frame 0 has {expected} (connectivity must be fixed)")]
    FaceCountMismatch { expected: usize, found: usize },
    #[error("face {face} differs from frame 0's (connectivity must be fixed)")]
    FaceMismatch { face: usize },
    #[error("face {face} uses vertex {index} but there are only {vertices} vertices")]
    FaceIndexOutOfRange { face: usize, index: i64, vertices: usize },
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite { vertex: usize },
    #[error("face with {corners} corners (expected at least 3)")]
    TooFewCorners { corners: usize },
    #[error("too many vertices: {found} (max {max})")]
    TooManyVertices { found: usize, max: usize },
    #[error("{0}")]
    Parse(String),
    #[error("{0}")]
    Io(#[source] std::io::Error),
}

impl InputError {
    pub fn new(kind: InputErrorKind) -> Self {
        InputError { location: Location::default(), kind }
    }
    pub fn in_file(mut self, file: impl Into<PathBuf>) -> Self {
        self.location.file = Some(file.into());
        self
    }
    pub fn at_line(mut self, line: usize) -> Self {
        self.location.line = Some(line);
        self
    }
    pub fn at_frame(mut self, frame: usize) -> Self {
        self.location.frame = Some(frame);
        self
    }
}

/// A source's read error met while writing a file (`io::write_pc2` of a decoder's frames):
/// `InvalidData`, with the error's message.
impl From<InputError> for std::io::Error {
    fn from(e: InputError) -> Self {
        std::io::Error::new(std::io::ErrorKind::InvalidData, e.to_string())
    }
}

impl From<InputErrorKind> for InputError {
    fn from(kind: InputErrorKind) -> Self {
        InputError::new(kind)
    }
}

/// An encoder setting out of range. Messages state the allowed range (rav1e's habit).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Malformed `.dms` bytes: what was wrong and the byte offset where parsing stopped.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
#[error("{kind} (at byte {offset})")]
pub struct FormatError {
    pub offset: u64,
    pub kind: FormatErrorKind,
}

/// The kinds of malformed data. Kept open so that details can grow.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
#[non_exhaustive]
pub enum FormatErrorKind {
    #[error("bad magic (not a .dms file)")]
    BadMagic,
    #[error("truncated: needed {needed} more bytes")]
    Truncated { needed: u64 },
    #[error("checksum mismatch in {what}")]
    Checksum { what: String },
    #[error("{0}")]
    Invalid(String),
    #[error("{0} trailing bytes after the last section")]
    TrailingBytes(u64),
}

impl FormatError {
    pub fn new(offset: u64, kind: FormatErrorKind) -> Self {
        FormatError { offset, kind }
    }
    pub fn invalid(offset: u64, msg: impl Into<String>) -> Self {
        FormatError { offset, kind: FormatErrorKind::Invalid(msg.into()) }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
