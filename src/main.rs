//! The `corplex` binary: parse the command line, run, map errors to exit
//! status (2 bad input or usage, 1 anything else).

fn main() {
    use clap::Parser;
    let cli = corplex::cli::Cli::parse();
    if let Err(e) = corplex::cli::run(cli) {
        eprintln!("corplex: error: {e}");
        std::process::exit(e.exit_code());
    }
}
