//! The `cmws` binary: everything lives in the library.

fn main() {
    std::process::exit(cmws::cli::main());
}
