//! The `tactus` command line: argument parsing and dispatch only (see `tactus --help`).

fn main() {
    std::process::exit(tactus::cli::main_with_args(std::env::args_os()));
}
