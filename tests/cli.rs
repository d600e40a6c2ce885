//! The command line (clap): flags, defaults, errors that name the flag, completions. The
//! numbers behind the commands are checked elsewhere; here only the front end.

use std::process::{Command, Output};

fn sdrelay(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sdrelay")).args(args).output().expect("runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn usage_errors_name_the_flag_and_exit_2() {
    for (args, needle) in [
        (&["design", "--bogus", "1"][..], "'--bogus'"),
        (&["design", "--a2", "1", "--a2", "2"][..], "'--a2 <A2>' cannot be used multiple times"),
        (&["design", "--json=1"][..], "'--json'"),
        (&["design", "--n"][..], "'--n <N>'"),
        (&["design", "--n", "x"][..], "'--n <N>'"),
        (&["design", "--pulse", "foo"][..], "unknown pulse `foo`"),
        (&["design", "--method", "lifted"][..], "unknown synthesis method `lifted`"),
        (&["ber", "--canceller", "xx"][..], "'--canceller <CANCELLER>'"),
        (&["ber", "--noise", "wideband:0"][..], "wideband factor"),
        (&["fmu", "--bad"][..], "'--bad'"),
        (&["nocmd"][..], "'nocmd'"),
    ] {
        let o = sdrelay(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn library_validation_names_the_parameter() {
    // negative numbers are values, not flags: the library's range check answers
    for (args, needle) in [
        (&["ber", "--offset", "-0.5", "--symbols", "64"][..], "invalid parameter `offset`"),
        (&["ber", "--a2", "-1"][..], "invalid parameter `a2`"),
        (&["design", "--eps", "2"][..], "invalid parameter `eps`"),
        (&["design", "--method", "exact", "--m", "1"][..], "invalid parameter `m`"),
        (&["design", "--method", "exact", "--tol", "1e-10"][..], "invalid parameter `tol`"),
        (&["plant", "--tol", "1"][..], "invalid parameter `tol`"),
    ] {
        let o = sdrelay(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn defaults_and_json() {
    let o = sdrelay(&["ber", "--symbols", "640", "--canceller", "ideal", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (v["pulse"].as_str(), v["ebn0_db"].as_f64(), v["a2"].as_f64(), v["seed"].as_u64()),
        (Some("square"), Some(2.0), Some(2000.0), Some(1))
    );
    assert_eq!(v["bits"].as_u64(), Some(640));
}

#[test]
fn help_and_completions() {
    let o = sdrelay(&["ber", "--help"]);
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    assert!(help.contains("--design-a2") && help.contains("[default: 57600]"), "{help}");
    for shell in ["bash", "zsh", "fish"] {
        let o = sdrelay(&["completions", shell]);
        assert!(o.status.success(), "{shell}");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(text.contains("fine-n") && text.contains("paper"), "{shell}");
    }
    assert_eq!(sdrelay(&["completions", "tcsh"]).status.code(), Some(2));
    // no command: the help, on stderr, as a usage error
    let o = sdrelay(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("Commands:"));
}

/// `design --out` writes no timings (results/ must not change from run to run), so two runs
/// give the same file; the stdout JSON keeps them (`time_ms`).
#[test]
fn saved_design_records_are_reproducible() {
    let dir = std::env::temp_dir().join(format!("sdrelay-cli-design-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let files: Vec<_> = (0..2).map(|i| dir.join(format!("d{i}.json"))).collect();
    let mut stdout = vec![];
    for f in &files {
        let o = sdrelay(&["design", "--n", "4", "--fine-n", "0", "--json", "--out", f.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        stdout.push(serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap());
    }
    let saved: Vec<String> = files.iter().map(|f| std::fs::read_to_string(f).unwrap()).collect();
    assert_eq!(saved[0], saved[1]);
    let rec: serde_json::Value = serde_json::from_str(&saved[0]).unwrap();
    assert!(rec.get("time_ms").is_none() && rec["gamma"].as_f64() == stdout[0]["gamma"].as_f64(), "{}", saved[0]);
    assert!(stdout.iter().all(|v| v["time_ms"]["total"].as_f64().is_some_and(|t| t >= 0.0)));
    std::fs::remove_dir_all(&dir).ok();
}
