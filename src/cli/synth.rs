//! `pisces synth` (not yet implemented).

/// Options of `pisces synth`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pisces synth` is not implemented yet")
}
