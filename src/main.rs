//! The `shearwarp` command-line tool; see `shearwarp --help`.

mod cli;

fn main() {
    std::process::exit(cli::main());
}
