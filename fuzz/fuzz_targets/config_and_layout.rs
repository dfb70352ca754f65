//! Config and layout parsing on arbitrary text: the navigation config
//! (`configs/nav.toml`: parse + validate) and obstacle layouts (TOML and
//! JSON, as `lpnav plan --layout` and the evaluator read them). Each must
//! return a value or an error, never panic; a layout that parses must
//! answer geometry queries.
#![no_main]
use libfuzzer_sys::fuzz_target;
use lpnav_teacher::{parse_layout, LayoutFormat};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = lpnav_nav::NavConfig::from_toml_str(text);
    for format in [LayoutFormat::Toml, LayoutFormat::Json] {
        if let Ok(layout) = parse_layout(text, format, Path::new("<fuzz>")) {
            let _ = layout.validate();
            let _ = layout.clearance([layout.spawn.x, layout.spawn.y]);
            let _ = layout.clearance(layout.goal);
            for o in &layout.obstacles {
                let _ = o.corners();
            }
        }
    }
});
