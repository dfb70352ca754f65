//! The `lpnav` binary itself (the one `scripts/main.sh` runs): every command
//! the README's table lists is one it has. Being an integration test of this
//! package, it also makes `cargo test --workspace` build that binary, so the
//! main job finds it built after the test suite ran.
use std::process::Command;

const LPNAV: &str = env!("CARGO_BIN_EXE_lpnav");

#[test]
fn every_command_of_the_readme_table_exists() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md")).expect("README.md");
    let listed: Vec<String> = readme
        .lines()
        .filter(|l| l.starts_with("| `lpnav "))
        .flat_map(|l| l.split("`lpnav ").skip(1).map(|rest| rest.split([' ', '`']).next().unwrap_or("").to_string()).collect::<Vec<_>>())
        .collect();
    assert!(listed.len() >= 15, "the README's table lists the commands: {listed:?}");
    for command in &listed {
        let out = Command::new(LPNAV).args([command.as_str(), "--help"]).output().expect("run lpnav");
        assert!(
            out.status.success(),
            "`lpnav {command} --help` failed: the README lists a command the binary lacks\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let out = Command::new(LPNAV).arg("no-such-command").output().expect("run lpnav");
    assert!(!out.status.success(), "an unknown command is refused");
}
