//! Typed access to fields of a parsed YAML/JSON document, with errors that name the field.

use std::path::Path;

use serde_yaml::Value;

use super::error::CalibError;

/// A view of one mapping in a document, remembering the file and the dotted path for errors.
pub struct Fields<'a> {
    file: &'a Path,
    prefix: String,
    value: &'a Value,
}

impl<'a> Fields<'a> {
    /// Wraps the document root; it must be a mapping.
    pub fn root(file: &'a Path, value: &'a Value) -> Result<Self, CalibError> {
        if !value.is_mapping() {
            return Err(CalibError::Parse {
                file: file.into(),
                message: "the document must be a mapping of field names to values".into(),
            });
        }
        Ok(Self {
            file,
            prefix: String::new(),
            value,
        })
    }

    /// The dotted name of a field under this view.
    pub fn name(&self, key: &str) -> String {
        if self.prefix.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.prefix)
        }
    }

    /// The file this view reads.
    pub fn file(&self) -> &'a Path {
        self.file
    }

    /// True when the field exists.
    pub fn has(&self, key: &str) -> bool {
        self.value.get(key).is_some()
    }

    /// The raw value of a field, or a `Missing` error with `hint`.
    pub fn get(&self, key: &str, hint: &str) -> Result<&'a Value, CalibError> {
        self.value
            .get(key)
            .ok_or_else(|| CalibError::missing(self.file, self.name(key), hint))
    }

    /// A nested mapping.
    pub fn child(&self, key: &str, hint: &str) -> Result<Fields<'a>, CalibError> {
        let value = self.get(key, hint)?;
        if !value.is_mapping() {
            return Err(CalibError::invalid(
                self.file,
                self.name(key),
                "must be a mapping",
            ));
        }
        Ok(Fields {
            file: self.file,
            prefix: self.name(key),
            value,
        })
    }

    /// A number.
    pub fn f64(&self, key: &str, hint: &str) -> Result<f64, CalibError> {
        let value = self.get(key, hint)?;
        number(value).ok_or_else(|| {
            CalibError::invalid(
                self.file,
                self.name(key),
                format!("must be a number, got {}", show(value)),
            )
        })
    }

    /// A positive integer that fits `u32`.
    pub fn u32(&self, key: &str, hint: &str) -> Result<u32, CalibError> {
        let value = self.get(key, hint)?;
        value
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .ok_or_else(|| {
                CalibError::invalid(
                    self.file,
                    self.name(key),
                    format!("must be a non-negative integer, got {}", show(value)),
                )
            })
    }

    /// A string.
    pub fn str(&self, key: &str, hint: &str) -> Result<&'a str, CalibError> {
        let value = self.get(key, hint)?;
        value.as_str().ok_or_else(|| {
            CalibError::invalid(
                self.file,
                self.name(key),
                format!("must be a string, got {}", show(value)),
            )
        })
    }

    /// A list of numbers, flattening nested lists (so `[[1,2],[3,4]]` and `[1,2,3,4]` both work),
    /// with exactly one of the `lengths` accepted.
    pub fn numbers(
        &self,
        key: &str,
        lengths: &[usize],
        hint: &str,
    ) -> Result<Vec<f64>, CalibError> {
        let value = self.get(key, hint)?;
        let name = self.name(key);
        numbers_of(self.file, &name, value, lengths)
    }
}

/// Flattens a (possibly nested) list of numbers and checks its length.
pub fn numbers_of(
    file: &Path,
    name: &str,
    value: &Value,
    lengths: &[usize],
) -> Result<Vec<f64>, CalibError> {
    let mut out = Vec::new();
    flatten(file, name, value, &mut out)?;
    if !lengths.is_empty() && !lengths.contains(&out.len()) {
        return Err(CalibError::invalid(
            file,
            name,
            format!("has {} numbers; expected {}", out.len(), join(lengths)),
        ));
    }
    Ok(out)
}

fn flatten(file: &Path, name: &str, value: &Value, out: &mut Vec<f64>) -> Result<(), CalibError> {
    match value {
        Value::Sequence(items) => {
            for item in items {
                flatten(file, name, item, out)?;
            }
            Ok(())
        }
        other => match number(other) {
            Some(v) => {
                out.push(v);
                Ok(())
            }
            None => Err(CalibError::invalid(
                file,
                name,
                format!("element {} is {}, not a number", out.len(), show(other)),
            )),
        },
    }
}

/// A YAML number (also `.nan` / `.inf`, which validation then rejects by name).
fn number(value: &Value) -> Option<f64> {
    match value {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.trim().to_ascii_lowercase().as_str() {
            "nan" => Some(f64::NAN),
            "inf" | "infinity" => Some(f64::INFINITY),
            "-inf" | "-infinity" => Some(f64::NEG_INFINITY),
            _ => None,
        },
        _ => None,
    }
}

fn show(value: &Value) -> String {
    match value {
        Value::Null => "null".into(),
        Value::String(s) => format!("the string {s:?}"),
        Value::Sequence(_) => "a list".into(),
        Value::Mapping(_) => "a mapping".into(),
        Value::Bool(b) => format!("the boolean {b}"),
        Value::Number(n) => n.to_string(),
        Value::Tagged(_) => "a tagged value".into(),
    }
}

fn join(lengths: &[usize]) -> String {
    lengths
        .iter()
        .map(|n| n.to_string())
        .collect::<Vec<_>>()
        .join(" or ")
}

/// Parses YAML text into a document, naming the file on failure.
pub fn parse_yaml(file: &Path, text: &str) -> Result<Value, CalibError> {
    serde_yaml::from_str(text).map_err(|e| CalibError::Parse {
        file: file.into(),
        message: e.to_string(),
    })
}

/// Parses JSON text into a document (as a YAML value), naming the file on failure.
pub fn parse_json(file: &Path, text: &str) -> Result<Value, CalibError> {
    let json: serde_json::Value = serde_json::from_str(text).map_err(|e| CalibError::Parse {
        file: file.into(),
        message: e.to_string(),
    })?;
    serde_yaml::to_value(json).map_err(|e| CalibError::Parse {
        file: file.into(),
        message: e.to_string(),
    })
}

/// Reads a file to a string, naming it on failure.
pub fn read(file: &Path) -> Result<String, CalibError> {
    std::fs::read_to_string(file).map_err(|source| CalibError::Io {
        file: file.into(),
        source,
    })
}
