//! Feeds arbitrary bytes to the envelope decoder: it must return an error or a
//! message, never panic, and whatever decodes must re-encode to a message that
//! decodes to the same value.
#![no_main]
use libfuzzer_sys::fuzz_target;
use lpnav_proto::envelope::{decode_any, AnyMessage};
use lpnav_proto::{envelope, SCHEMA_VERSION};

fn reencode(env: &lpnav_proto::Envelope<AnyMessage>) -> Vec<u8> {
    envelope::encode_any(&env.header, &env.message).expect("a decoded message is valid, so it must encode")
}

fuzz_target!(|data: &[u8]| {
    // Raw bytes, and the same bytes behind a valid prefix so the fuzzer
    // reaches the bincode sections quickly.
    let mut framed = Vec::with_capacity(data.len() + 8);
    framed.extend_from_slice(b"LPNV");
    framed.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    framed.extend_from_slice(data);
    for bytes in [data, framed.as_slice()] {
        if let Ok(env) = decode_any(bytes) {
            let again = decode_any(&reencode(&env)).expect("re-encoded message decodes");
            assert_eq!(again.message, env.message);
        }
    }
});
