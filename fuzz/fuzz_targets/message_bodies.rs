//! Every message kind's body decoder and `validate`, reached directly: the
//! first input byte picks the kind, a valid prefix and header are put in
//! front, and the rest is the body. Whatever decodes must be valid (decode
//! runs `validate`), re-encode, and decode to the same value.
#![no_main]
use libfuzzer_sys::fuzz_target;
use lpnav_proto::envelope::{self, decode_any, AnyMessage};
use lpnav_proto::{Header, MessageKind, MAGIC, SCHEMA_VERSION};

fn reencode(env: &lpnav_proto::Envelope<AnyMessage>) -> Vec<u8> {
    envelope::encode_any(&env.header, &env.message).expect("a decoded message is valid, so it must encode")
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, body)) = data.split_first() else {
        return;
    };
    let kind = MessageKind::ALL[pick as usize % MessageKind::ALL.len()];
    // A real header: the bytes of a NavGoal envelope up to its body.
    let header = Header {
        run_id: "fuzz".into(),
        sender_id: "fuzz".into(),
        seq: u64::MAX,
        timestamp_ns: 0,
    };
    let goal = lpnav_proto::messages::NavGoal {
        goal_body: [0.0; 2],
        speed: 0.0,
        stamp_ns: 0,
    };
    let template = envelope::encode(&header, &goal).expect("encode template");
    let (_, _, body_start) = envelope::peek(&template).expect("template peeks");
    let mut bytes = Vec::with_capacity(body_start + body.len());
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&SCHEMA_VERSION.to_le_bytes());
    bytes.push(kind as u8);
    bytes.push(0);
    bytes.extend_from_slice(&template[8..body_start]);
    bytes.extend_from_slice(body);
    if let Ok(env) = decode_any(&bytes) {
        let again = decode_any(&reencode(&env)).expect("re-encoded message decodes");
        assert_eq!(again.message, env.message);
        assert_eq!(again.header, header);
    }
});
