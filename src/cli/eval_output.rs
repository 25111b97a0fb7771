//! What every `bevheight eval` job shares: the output options, the class list and the JSON
//! writer.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;

use crate::eval::{Class, EvalError};

/// The output options shared by every `eval` subcommand.
#[derive(Debug, Args)]
pub struct OutputArgs {
    /// Write the AP numbers as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write precision–recall PNGs into this folder.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Classes to evaluate, comma separated (Car, Pedestrian, Cyclist, Bus, Big_Vehicle).
    #[arg(long, value_delimiter = ',', default_value = "Car,Pedestrian,Cyclist")]
    pub classes: Vec<String>,
}

/// Parses the class list.
pub fn parse_classes(names: &[String]) -> Result<Vec<Class>, EvalError> {
    let classes = names
        .iter()
        .filter(|n| !n.trim().is_empty())
        .map(|n| Class::parse(n).ok_or_else(|| EvalError::UnknownClass(n.clone())))
        .collect::<Result<Vec<_>, _>>()?;
    if classes.is_empty() {
        return Err(EvalError::NoClasses);
    }
    Ok(classes)
}

/// Writes `json` pretty-printed to `path`, errors naming the file.
pub fn write_json(path: &std::path::Path, json: &serde_json::Value) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(json).map_err(|source| EvalError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))?;
    tracing::info!(file = %path.display(), "JSON written");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_list() {
        let names = ["car".to_string(), " Cyclist".to_string()];
        assert_eq!(parse_classes(&names).unwrap(), [Class::Car, Class::Cyclist]);
        assert!(parse_classes(&["Truck".to_string()]).is_err());
        assert!(parse_classes(&[String::new()]).is_err());
    }
}
