//! `pisces run` (not yet implemented).

/// Options of `pisces run`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pisces run` is not implemented yet")
}
