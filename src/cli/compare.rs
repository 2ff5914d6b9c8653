//! `pisces compare` (not yet implemented).

/// Options of `pisces compare`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pisces compare` is not implemented yet")
}
