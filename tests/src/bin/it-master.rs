//! The `master` binary under a name of this package (for the tests).

fn main() -> std::process::ExitCode {
    master::cli::main()
}
