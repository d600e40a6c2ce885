fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let r = match argv.first().map(String::as_str) {
        // `sdrelay fmu [--out DIR]`: build target/fmu/<ModelIdentifier>.fmu
        Some("fmu") => sdrelay::fmu::package::main(&argv[1..]).map_err(|e| e.to_string()),
        _ => sdrelay::cli::run(&argv).map_err(|e| e.to_string()),
    };
    if let Err(e) = r {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
}
