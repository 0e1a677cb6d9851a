//! `lodestar config`: the effective config, every key, as TOML: a file merged over the
//! built-in defaults, with the paths `run` and `train` would resolve.

use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// The config file (default: the embedded pipeline/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn run(a: ConfigArgs) -> anyhow::Result<()> {
    let config = super::load_config(a.config.as_deref())?;
    print!("{}", toml::to_string(&config)?);
    Ok(())
}
