//! Command-line front end: `sdrelay <command> [--flag value ...]`.

pub mod args;
pub mod ber;
pub mod design;
pub mod paper;
pub mod plant;

use crate::error::Result;

const USAGE: &str = "usage: sdrelay <command> [options]

commands:
  design   design the canceller: --pulse square|rrc [--n 16] [--a2 2000] [--m 0] [--eps 1e-4]
           [--tol 1e-6] [--fine-n 256] [--json] [--out FILE]
  ber      one BER point, exact closed-loop simulation: --pulse square|rrc --ebn0 DB --a2 A
           --symbols S --seed K [--json] [--canceller proposed|discrete|none|ideal]
           [--design-a2 A] [--r R] [--phase-deg D] [--noise bandlimited|wideband|wideband:K]
           [--rx-delay H] [--offset H] [--rx-bins B]
  paper    the whole BER study into results/: [--out DIR] [--seed K] [--symbols S] [--scale K]
           [--wideband K] [--threads T]
  fmu      build target/fmu/<ModelIdentifier>.fmu for every FMU [--out DIR]
  plant    print the lifted, regularised generalized plant as JSON (same options as design)
";

/// Writes command output to stdout; a closed pipe (`sdrelay ... | head`) is not an error.
pub fn emit(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

/// Runs one command line (without the program name); returns the process exit code.
pub fn run(argv: &[String]) -> Result<()> {
    let Some((cmd, rest)) = argv.split_first() else {
        eprint!("{USAGE}");
        return Err(crate::Error::param("command", "missing"));
    };
    if cmd == "fmu" {
        return crate::fmu::package::main(rest).map_err(crate::Error::Io);
    }
    let args = args::Args::parse(rest)?;
    match cmd.as_str() {
        "design" => design::run(&args),
        "ber" => ber::run(&args),
        "paper" => paper::run(&args),
        "plant" => plant::run(&args),
        "help" | "--help" | "-h" => {
            print!("{USAGE}");
            Ok(())
        }
        other => {
            eprint!("{USAGE}");
            Err(crate::Error::param("command", format!("unknown command `{other}`")))
        }
    }
}
