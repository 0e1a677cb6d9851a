//! `lodestar model params`: the presets and their parameter counts.

use clap::Subcommand;
use lodestar_gan::{Gan, Preset};

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Print each preset's width and parameter counts (G, D_map, D_point).
    Params,
}

pub fn run(cmd: ModelCommand) -> anyhow::Result<()> {
    let ModelCommand::Params = cmd;
    println!("| preset | width | generator | d_map | d_point |");
    println!("|---|---|---|---|---|");
    for preset in Preset::ALL {
        let gan = Gan::new(preset, 0, &candle_core::Device::Cpu)?;
        let (g, m, p) = gan.parameter_counts();
        println!("| {preset} | {} | {g} | {m} | {p} |", preset.width());
    }
    Ok(())
}
