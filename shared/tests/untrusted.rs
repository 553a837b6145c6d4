//! Whatever parses external input never panics: scenario and rig files (arbitrary text,
//! and the shipped files with random edits), boundary logs (in `boundary.rs`).

use float_shared::rig::RigConfig;
use float_shared::scenario::{Scenario, DEFAULT_SCENARIO};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_is_an_error_not_a_panic(text in "\\PC{0,400}") {
        let _ = Scenario::from_str(&text, "fuzz.toml", "fuzz");
        let _ = toml::from_str::<RigConfig>(&text).map(|c| c.validate());
    }

    #[test]
    fn edited_scenarios_are_errors_or_valid_never_panics(
        cuts in proptest::collection::vec((0usize..DEFAULT_SCENARIO.len(), 0usize..40, "\\PC{0,12}"), 1..4)
    ) {
        let mut s = DEFAULT_SCENARIO.to_string();
        for (at, len, with) in cuts {
            let mut a = at.min(s.len());
            while !s.is_char_boundary(a) { a -= 1; }
            let mut b = (a + len).min(s.len());
            while !s.is_char_boundary(b) { b -= 1; }
            s.replace_range(a..b, &with);
        }
        if let Err(e) = Scenario::from_str(&s, "edited.toml", "edited") {
            prop_assert!(e.to_string().contains("edited.toml"), "{}", e);
        }
    }
}
