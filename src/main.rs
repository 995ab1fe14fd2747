//! The `viscomelt` binary: forwards to [`viscomelt::cli`].

fn main() -> std::process::ExitCode {
    viscomelt::cli::main_with_args(std::env::args_os())
}
