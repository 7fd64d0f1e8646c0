//! The `worker` binary: see [`worker::cli_main`].

fn main() -> std::process::ExitCode {
    worker::cli_main()
}
