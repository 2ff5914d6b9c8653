//! The `pisces` binary: the command line of [`pisces::cli::main`].

// Link the model crate so its typetag registrations exist.
use pisces_models as _;

fn main() {
    pisces::cli::main()
}
