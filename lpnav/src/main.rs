fn main() -> anyhow::Result<()> {
    lpnav::run_cli()
}
