//! `my-pisces`: the `pisces` command line with the models of `my_models` linked in.

use my_models as _;

fn main() {
    pisces::cli::main()
}
