//! `my-pisces-sampler`: the `pisces` command line with the sampler of `my_sampler` linked in.

use my_sampler as _;

fn main() {
    pisces::cli::main()
}
