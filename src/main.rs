//! The `pdcast` binary: parse, run, and turn any error into one `error:` line and exit code 2
//! (a training run stopped by SIGINT / SIGTERM: 128 + the signal, 130 / 143).
use clap::Parser;

fn main() {
    let cli = pdcast::cli::Cli::parse();
    if let Err(e) = pdcast::cli::run(cli) {
        eprintln!("error: {e:#}");
        let code = e
            .chain()
            .find_map(|c| c.downcast_ref::<pdcast::train::interrupt::Interrupted>())
            .map_or(2, |i| i.exit_code());
        std::process::exit(code);
    }
}
