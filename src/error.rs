//! One error type for the whole library: every failure names what was wrong and why.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A parameter is out of its accepted range; `name` is the parameter, `reason` says why.
    InvalidParameter { name: String, reason: String },
    /// A numerical routine could not deliver a trustworthy answer.
    Numerical(String),
    /// The design problem has no admissible solution under the given assumptions.
    Infeasible(String),
    /// Reading or writing a file failed.
    Io(String),
}

impl Error {
    pub fn param(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { name: name.into(), reason: reason.into() }
    }
    pub fn numerical(msg: impl Into<String>) -> Self {
        Error::Numerical(msg.into())
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidParameter { name, reason } => write!(f, "invalid parameter `{name}`: {reason}"),
            Error::Numerical(m) => write!(f, "numerical failure: {m}"),
            Error::Infeasible(m) => write!(f, "infeasible design: {m}"),
            Error::Io(m) => write!(f, "i/o error: {m}"),
        }
    }
}

impl std::error::Error for Error {}

pub type Result<T> = std::result::Result<T, Error>;
