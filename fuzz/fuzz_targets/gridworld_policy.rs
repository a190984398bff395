//! `Gridworld::parse_policy` on arbitrary text: a policy or a typed error, never a panic; a
//! parsed policy renders back to text that parses to the same policy.
#![no_main]

use std::sync::OnceLock;

use envs::{Gridworld, GridworldParams};
use libfuzzer_sys::fuzz_target;

fn grid() -> &'static Gridworld {
    static GRID: OnceLock<Gridworld> = OnceLock::new();
    GRID.get_or_init(|| {
        GridworldParams::new(4, 3)
            .wall(1, 1)
            .goal(3, 0, 1.0)
            .hazard(3, 1, -1.0)
            .check()
            .and_then(|p| p.build())
            .expect("a valid gridworld")
    })
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    if let Ok(policy) = grid().parse_policy(&text) {
        let drawn = grid().render_policy(&policy).expect("a parsed policy fits its grid");
        let again = grid().parse_policy(&drawn).expect("a rendered policy parses");
        assert_eq!(again, policy);
    }
});
