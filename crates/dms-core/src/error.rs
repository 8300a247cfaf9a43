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
    UnsupportedVersion {
        /// The file's major version.
        found: u16,
        /// The highest major version this build reads ([`crate::container::MAJOR`]).
        max: u16,
    },
    /// Decoding would exceed a caller-set [`crate::Limits`] bound, or an encoder's input
    /// exceeds [`crate::Limits::default`] (so that any default decoder reads every file).
    #[error("limit exceeded: {what} ({value} > {limit})")]
    LimitsExceeded {
        /// The quantity: "vertices", "frames", "triangles", "positions (vertices x frames)",
        /// "file bytes" or "buffered bytes" (bytes fed to a [`crate::ProgressiveDecoder`]).
        what: &'static str,
        /// Its value in the stream, or the bytes held so far.
        value: u64,
        /// The caller's bound for it.
        limit: u64,
    },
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
    /// The file at fault, when the input came from files.
    pub file: Option<PathBuf>,
    /// The line in a text file (OBJ), numbered from 1.
    pub line: Option<usize>,
    /// The frame, numbered from 0.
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
    /// Where the problem was found (empty when it is not tied to a place).
    pub location: Location,
    /// What is wrong.
    pub kind: InputErrorKind,
}

/// What is wrong with an input sequence. Frames and faces are numbered from 0.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InputErrorKind {
    /// The input has no frame: no positions, a PC2 or MDD file with no sample, or a folder,
    /// list or pattern that names no OBJ file.
    #[error("no frames (expected at least 1)")]
    NoFrames,
    /// The input has no vertex (N = 0).
    #[error("no vertices")]
    NoVertices,
    /// A frame has another number of vertices than frame 0 (the location names the frame).
    #[error("{found} vertices, but frame 0 has {expected}")]
    VertexCountMismatch {
        /// Frame 0's vertex count, N.
        expected: usize,
        /// The frame's vertex count (for positions given in one list, those of the last,
        /// incomplete frame).
        found: usize,
    },
    /// An OBJ frame after frame 0 has another number of triangles than frame 0.
    #[error("{found} faces, but frame 0 has {expected} (connectivity must be fixed)")]
    FaceCountMismatch {
        /// Frame 0's triangle count, after triangulation.
        expected: usize,
        /// The frame's triangle count, after triangulation.
        found: usize,
    },
    /// An OBJ frame after frame 0 has a triangle that is not frame 0's (the location names its
    /// line).
    #[error("face {face} differs from frame 0's (connectivity must be fixed)")]
    FaceMismatch {
        /// The first triangle that differs, numbered from 0 after triangulation.
        face: usize,
    },
    /// A face uses a vertex that does not exist.
    #[error("face {face} uses vertex {index} but there are only {vertices} vertices")]
    FaceIndexOutOfRange {
        /// The face, numbered from 0 (OBJ: triangles after triangulation).
        face: usize,
        /// The vertex index: from 0 for [`crate::Sequence::new`]; as written in an OBJ file
        /// (from 1, or negative to count back from the last vertex read).
        index: i64,
        /// The vertices the index may refer to: N, or for an OBJ index of 0 or below, the
        /// vertices read before the face.
        vertices: usize,
    },
    /// A coordinate is NaN or infinite (OBJ: also a number too large for `f32`); the location
    /// names the frame.
    #[error("vertex {vertex} has a non-finite coordinate")]
    NonFinite {
        /// The vertex, numbered from 0.
        vertex: usize,
    },
    /// An OBJ face has fewer than 3 corners.
    #[error("face with {corners} corners (expected at least 3)")]
    TooFewCorners {
        /// The corners it has.
        corners: usize,
    },
    /// The input has more than [`crate::MAX_VERTICES`] vertices.
    #[error("too many vertices: {found} (max {max})")]
    TooManyVertices {
        /// The vertex count (OBJ: the count reached when reading stopped).
        found: usize,
        /// [`crate::MAX_VERTICES`].
        max: usize,
    },
    /// Any other malformed input, said in the message: a bad number or header, files that do
    /// not match each other, attributes that do not fit the mesh, frames read outside the
    /// sequence.
    #[error("{0}")]
    Parse(String),
    /// A file could not be read (the operating system's error).
    #[error("{0}")]
    Io(#[source] std::io::Error),
}

impl InputError {
    /// An error with no location yet; the builders below add it.
    ///
    /// ```
    /// use dms_core::{InputError, InputErrorKind};
    /// let e = InputError::new(InputErrorKind::NoVertices).in_file("a.obj").at_line(3);
    /// assert_eq!(e.to_string(), "a.obj:3: no vertices");
    /// let e = InputError::new(InputErrorKind::NonFinite { vertex: 7 }).at_frame(2);
    /// assert_eq!(e.to_string(), "frame 2: vertex 7 has a non-finite coordinate");
    /// ```
    pub fn new(kind: InputErrorKind) -> Self {
        InputError { location: Location::default(), kind }
    }
    /// The same error, in file `file`.
    pub fn in_file(mut self, file: impl Into<PathBuf>) -> Self {
        self.location.file = Some(file.into());
        self
    }
    /// The same error, at line `line` (from 1).
    pub fn at_line(mut self, line: usize) -> Self {
        self.location.line = Some(line);
        self
    }
    /// The same error, in frame `frame` (from 0).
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
    /// The byte offset where parsing stopped, from the start of the file; in a connectivity
    /// error, from the start of the CONN payload (`docs/format.md`, 2.2); 0 where no place
    /// applies (side info, a frame outside the sequence).
    pub offset: u64,
    /// What was wrong.
    pub kind: FormatErrorKind,
}

/// The kinds of malformed data. Kept open so that details can grow.
#[derive(Debug, Clone, thiserror::Error, PartialEq, Eq)]
#[non_exhaustive]
pub enum FormatErrorKind {
    /// The first 4 bytes are not [`crate::container::MAGIC`].
    #[error("bad magic (not a .dms file)")]
    BadMagic,
    /// The data ends before what it declares or needs: a short preamble, base layer, section,
    /// coded payload or file.
    #[error("truncated: needed {needed} more bytes")]
    Truncated {
        /// How many more bytes were needed; 1 where the parser only knows that data ran out.
        needed: u64,
    },
    /// A CRC-32 does not match its bytes.
    #[error("checksum mismatch in {what}")]
    Checksum {
        /// What failed: "preamble", "base layer", or a chunk by its index.
        what: String,
    },
    /// Any other inconsistent field or section, said in the message.
    #[error("{0}")]
    Invalid(String),
    /// A known section, the connectivity or the file has bytes left after what it holds; the
    /// number of bytes left.
    #[error("{0} trailing bytes after the last section")]
    TrailingBytes(u64),
}

impl FormatError {
    /// An error of `kind` found at byte `offset`.
    pub fn new(offset: u64, kind: FormatErrorKind) -> Self {
        FormatError { offset, kind }
    }
    /// A [`FormatErrorKind::Invalid`] error at byte `offset` with the message `msg`.
    ///
    /// ```
    /// use dms_core::FormatError;
    /// let e = FormatError::invalid(40, "lifting levels 0 (expected 1..=16)");
    /// assert_eq!(e.to_string(), "lifting levels 0 (expected 1..=16) (at byte 40)");
    /// ```
    pub fn invalid(offset: u64, msg: impl Into<String>) -> Self {
        FormatError { offset, kind: FormatErrorKind::Invalid(msg.into()) }
    }
}

/// A result whose error is [`Error`] unless said otherwise.
pub type Result<T, E = Error> = std::result::Result<T, E>;
