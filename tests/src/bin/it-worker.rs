//! The `worker` binary under a name of this package (for the tests).

fn main() -> std::process::ExitCode {
    worker::cli_main()
}
