//! The lpnav command line, built inside the test package (see Cargo.toml).
fn main() -> anyhow::Result<()> {
    lpnav::run_cli()
}
