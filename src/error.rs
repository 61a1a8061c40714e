//! The library's one error type. Messages say what was wrong and where.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input data; `origin` names the file, folder or scene it came from.
    #[error("{origin}: {msg}")]
    Input { origin: String, msg: String },
    #[error("{path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    /// An option out of its range.
    #[error("invalid option: {0}")]
    Config(String),
    /// Something the run needs besides its inputs and options (a tool, a model) is not there;
    /// the message says what and where it comes from.
    #[error("{0}")]
    Missing(String),
    /// The data holds nothing to reconstruct.
    #[error("nothing to reconstruct: {0}")]
    EmptyScene(String),
    #[error(
        "no GPU adapter found{0}. Install a Vulkan driver (for a software one: `apt-get install \
         mesa-vulkan-drivers libvulkan1`, Mesa's lavapipe) or run with `--backend cpu`"
    )]
    NoAdapter(String),
    /// A wgpu validation error, out-of-memory or device loss.
    #[error("GPU error: {0}")]
    Gpu(String),
    #[error("GPU buffer mapping failed: {0}")]
    Map(#[from] wgpu::BufferAsyncError),
}

impl Error {
    pub fn input(source: impl std::fmt::Display, msg: impl Into<String>) -> Error {
        Error::Input { origin: source.to_string(), msg: msg.into() }
    }
    pub fn io(path: impl Into<PathBuf>, err: std::io::Error) -> Error {
        Error::Io { path: path.into(), err }
    }
}

/// A TOML error's reason, where it is (line and column of `text`) first: toml's own text
/// quotes the line over several lines before it says what is wrong.
pub fn toml_reason(text: &str, e: &toml::de::Error) -> String {
    let reason = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.rfind('\n').map_or(before.chars().count(), |i| before[i + 1..].chars().count()) + 1;
            format!("line {line}, column {column}: {reason}")
        }
        None => reason,
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
