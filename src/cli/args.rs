//! A small `--flag value` / `--switch` parser: every flag must be consumed by the command, so a
//! misspelt option is an error rather than silently ignored.

use crate::error::{Error, Result};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::str::FromStr;

pub struct Args {
    values: BTreeMap<String, Option<String>>,
    used: RefCell<Vec<String>>,
}

impl Args {
    pub fn parse(argv: &[String]) -> Result<Args> {
        let mut values = BTreeMap::new();
        let mut it = argv.iter().peekable();
        while let Some(a) = it.next() {
            let Some(name) = a.strip_prefix("--") else {
                return Err(Error::param(a, "unexpected positional argument"));
            };
            let (name, value) = match name.split_once('=') {
                Some((n, v)) => (n.to_string(), Some(v.to_string())),
                None => {
                    let v = match it.peek() {
                        Some(next) if !next.starts_with("--") => it.next().cloned(),
                        _ => None,
                    };
                    (name.to_string(), v)
                }
            };
            if values.insert(name.clone(), value).is_some() {
                return Err(Error::param(name, "given twice"));
            }
        }
        Ok(Args { values, used: RefCell::new(vec![]) })
    }

    fn mark(&self, name: &str) {
        self.used.borrow_mut().push(name.to_string());
    }

    /// A valued option parsed as T, or `default` when absent.
    pub fn get<T: FromStr>(&self, name: &str, default: T) -> Result<T>
    where
        T::Err: std::fmt::Display,
    {
        Ok(self.opt(name)?.unwrap_or(default))
    }

    pub fn opt<T: FromStr>(&self, name: &str) -> Result<Option<T>>
    where
        T::Err: std::fmt::Display,
    {
        self.mark(name);
        match self.values.get(name) {
            None => Ok(None),
            Some(None) => Err(Error::param(name, "needs a value")),
            Some(Some(v)) => v.parse::<T>().map(Some).map_err(|e| Error::param(name, format!("cannot parse `{v}`: {e}"))),
        }
    }

    /// A switch without value.
    pub fn flag(&self, name: &str) -> Result<bool> {
        self.mark(name);
        match self.values.get(name) {
            None => Ok(false),
            Some(None) => Ok(true),
            Some(Some(v)) => Err(Error::param(name, format!("is a switch and takes no value (got `{v}`)"))),
        }
    }

    /// Fails on any option the command did not ask for.
    pub fn finish(&self) -> Result<()> {
        let used = self.used.borrow();
        match self.values.keys().find(|k| !used.contains(k)) {
            Some(k) => Err(Error::param(k, "unknown option")),
            None => Ok(()),
        }
    }
}
