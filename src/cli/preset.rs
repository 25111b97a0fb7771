//! `bevheight preset from-official CONFIG.json -o P.yaml`: a preset from the official
//! experiment dicts (`backbone_conf`, `head_conf`, `ida_aug_conf`, `img_conf`), given either
//! bare or under a `config` key (as `bevheight_meta.json` holds them).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};

use crate::model::ModelConfig;

/// `bevheight preset …`.
#[derive(Debug, clap::Subcommand)]
pub enum PresetCommand {
    /// Builds a preset YAML from an official config JSON.
    FromOfficial {
        /// The official config JSON.
        config: PathBuf,
        /// Output preset YAML.
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
    },
}

/// Runs the job.
///
/// # Errors
/// On unreadable JSON or a config missing an official key (named in the message).
pub fn run(cmd: &PresetCommand) -> Result<ExitCode> {
    match cmd {
        PresetCommand::FromOfficial { config, out } => {
            let text = std::fs::read_to_string(config)
                .with_context(|| format!("reading {}", config.display()))?;
            let json: serde_json::Value = serde_json::from_str(&text)
                .with_context(|| format!("{}: not JSON", config.display()))?;
            let dicts = if json.get("backbone_conf").is_some() {
                &json
            } else {
                json.get("config").unwrap_or(&json)
            };
            let preset = ModelConfig::from_official(dicts)
                .with_context(|| format!("{}: official config", config.display()))?;
            let header = format!(
                "# Built by `bevheight preset from-official {}`.\n",
                config.display()
            );
            std::fs::write(out, header + &preset.to_yaml()?)
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!("wrote {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}
