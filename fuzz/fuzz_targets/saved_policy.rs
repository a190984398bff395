//! The readers of the forward and inverse experiments' saved files on arbitrary bytes:
//! `rl_core::persist::from_bytes` of a forward trial's policy (`mfp::experiment::SavedPolicy`,
//! `models/<method>/<i>.mfpm` of `mfp cartpole` and `mfp gridworld`) and of an inverse
//! gridworld model (`mfp::gridworld_irl::SavedIrlModel`). Each gives a value or a typed error,
//! never a panic or an allocation of a declared size; a value read encodes back to bytes that
//! read to the same encoding, and replaying a decoded policy is an error or a number, never a
//! panic.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use mfp::experiment::{LearnedPolicy, SavedPolicy};
use mfp::gridworld_irl::SavedIrlModel;
use rl_core::persist;

/// A valid `SavedPolicy` v1 file's header: the input is also read behind it, so the payload
/// decoder meets most inputs.
fn header() -> &'static [u8] {
    static HEADER: OnceLock<Vec<u8>> = OnceLock::new();
    HEADER.get_or_init(|| {
        let saved = SavedPolicy {
            experiment: "cartpole".into(),
            method: "cem".into(),
            trial: 0,
            seed: 0,
            episode: 0,
            ret: 0.0,
            value: None,
            policy: LearnedPolicy::Params(vec![0.0]),
            config: String::new(),
        };
        let file = persist::to_bytes(&saved).expect("a policy encodes");
        let payload = postcard::to_stdvec(&saved).expect("a policy encodes");
        file[..file.len() - payload.len()].to_vec()
    })
}

fn round_trip<T: persist::Persist>(bytes: &[u8]) -> Option<T> {
    let value = persist::from_bytes::<T>(bytes).ok()?;
    let encoded = persist::to_bytes(&value).expect("a decoded value encodes");
    let again: T = persist::from_bytes(&encoded).expect("an encoded value reads");
    assert_eq!(persist::to_bytes(&again).expect("encodes"), encoded);
    Some(value)
}

fuzz_target!(|data: &[u8]| {
    let mut framed = header().to_vec();
    framed.extend_from_slice(data);
    for bytes in [data, framed.as_slice()] {
        if let Some(saved) = round_trip::<SavedPolicy>(bytes) {
            // A decoded config is arbitrary text: replaying it is an error or a value. Grids
            // above 16 × 16 are left out, so that one input stays fast.
            let _ = mfp::cartpole::replay(&saved);
            let small = toml::from_str::<mfp::gridworld::GridworldOptions>(&saved.config)
                .map_or(true, |o| o.size <= 16);
            if small {
                let _ = mfp::gridworld::evaluate_saved(&saved);
            }
        }
        let _ = round_trip::<SavedIrlModel>(bytes);
    }
});
