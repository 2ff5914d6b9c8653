//! `pisces plot` (not yet implemented).

/// Options of `pisces plot`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pisces plot` is not implemented yet")
}
