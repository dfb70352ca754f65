fn main() {
    lpnav_build::emit_runpath();
}
