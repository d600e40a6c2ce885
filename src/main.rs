//! Command-line entry point: `sdrelay <command> [args]`.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let r = match args.first().map(String::as_str) {
        Some("fmu") => sdrelay::fmu::package::main(&args[1..]),
        _ => Err("usage: sdrelay fmu [--out DIR]   (build target/fmu/<ModelIdentifier>.fmu)".to_string()),
    };
    if let Err(e) = r {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
