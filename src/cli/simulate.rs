//! `pisces simulate` (not yet implemented).

/// Options of `pisces simulate`.
#[derive(clap::Args, Debug)]
pub struct Args {}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pisces simulate` is not implemented yet")
}
