fn main() -> std::process::ExitCode {
    hausr::cli::main()
}
