//! `lodestar completions SHELL` and `lodestar man`: the shell completions and man pages, made
//! from the same argument definitions as the parser, so they cannot drift from it.

use clap::{Args, CommandFactory};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct CompletionsArgs {
    /// The shell to complete for; the script goes to stdout (e.g. `lodestar completions bash >
    /// /etc/bash_completion.d/lodestar`).
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

#[derive(Debug, Args)]
pub struct ManArgs {
    /// Write `lodestar.1` and one page per subcommand (`lodestar-train.1`, …) into this folder
    /// instead of printing the top-level page to stdout.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn completions(a: CompletionsArgs) -> anyhow::Result<()> {
    let mut cmd = super::Cli::command();
    clap_complete::generate(a.shell, &mut cmd, "lodestar", &mut std::io::stdout());
    Ok(())
}

pub fn man(a: ManArgs) -> anyhow::Result<()> {
    let cmd = super::Cli::command();
    match a.out {
        None => clap_mangen::Man::new(cmd).render(&mut std::io::stdout())?,
        Some(dir) => {
            std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
            clap_mangen::generate_to(cmd, &dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        }
    }
    Ok(())
}
