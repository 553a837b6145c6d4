//! Whatever parses external input never panics: scenario and rig files (arbitrary text,
//! and the shipped files with random edits), boundary logs (arbitrary bytes in
//! `boundary.rs`; here a real log with random damage, which is always found). Calibration
//! files: in the processes crate (`calibrate.rs`).

use float_shared::boundary::{self, LogWriter, Record};
use float_shared::rig::RigConfig;
use float_shared::scenario::{Scenario, DEFAULT_SCENARIO};
use float_shared::wire::{EncoderFrame, PsdFrame, ServoCommand, ValveCommand};
use proptest::prelude::*;

const RIG: &str = include_str!("../../config/rig.toml");

/// A log of three ticks (PSD, encoders, servos, valves each), with some non-zero data.
fn sample_log() -> Vec<u8> {
    let mut v = Vec::new();
    let mut w = LogWriter::new(&mut v).unwrap();
    for t in 0..3u64 {
        let mut p = PsdFrame::default();
        p.stamp.tick = t;
        p.volts[1] = [0.5, 0.25, 0.125, 1.0];
        p.seen = 3;
        let mut e = EncoderFrame::default();
        e.stamp.tick = t;
        e.counts[2] = 1234;
        let mut s = ServoCommand::default();
        s.stamp.tick = t;
        s.hold = 1;
        let mut c = ValveCommand::default();
        c.stamp.tick = t;
        c.on_ns[5] = 4000;
        for r in [
            Record::Psd(p),
            Record::Encoders(e),
            Record::Servos(s),
            Record::Valves(c),
        ] {
            w.write(&r).unwrap();
        }
    }
    v
}

/// `text` with each `(at, len, with)` applied: `len` bytes from `at` replaced by `with`
/// (both ends moved back to character boundaries).
fn edit(text: &str, cuts: Vec<(usize, usize, String)>) -> String {
    let mut s = text.to_string();
    for (at, len, with) in cuts {
        let mut a = at.min(s.len());
        while !s.is_char_boundary(a) {
            a -= 1;
        }
        let mut b = (a + len).min(s.len());
        while !s.is_char_boundary(b) {
            b -= 1;
        }
        s.replace_range(a..b, &with);
    }
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_is_an_error_not_a_panic(text in "\\PC{0,400}") {
        let _ = Scenario::from_str(&text, "fuzz.toml", "fuzz");
        let _ = toml::from_str::<RigConfig>(&text).map(|c| c.validate());
        if let Err(e) = toml::from_str::<RigConfig>(&text) {
            let _ = float_shared::tomlpath::describe(&text, &e);
        }
    }

    #[test]
    fn edited_rig_files_are_errors_or_valid_never_panics(
        cuts in proptest::collection::vec((0usize..RIG.len(), 0usize..30, "\\PC{0,12}"), 1..4)
    ) {
        let s = edit(RIG, cuts);
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("untrusted");
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("edited.toml");
        std::fs::write(&p, &s).unwrap();
        if let Err(e) = RigConfig::from_file(&p) {
            prop_assert!(e.to_string().contains("edited.toml"), "{}", e);
        }
    }

    #[test]
    fn damaged_boundary_logs_are_found_never_panic(
        flips in proptest::collection::vec((0usize..4096, 1u8..=255), 1..6),
        cut in 0usize..4096,
    ) {
        let log = sample_log();
        let mut d = log.clone();
        let mut seen = std::collections::BTreeSet::new();
        for (i, x) in flips {
            // Each byte flipped once (two equal flips of a byte would cancel).
            let i = i % d.len();
            if seen.insert(i) {
                d[i] ^= x;
            }
        }
        prop_assert!(boundary::parse(&d).is_err(), "damage went unnoticed");
        let cut = cut % log.len();
        // A cut inside a record is an error; at a record boundary a shorter valid log.
        if let Ok(r) = boundary::parse(&log[..cut]) {
            prop_assert!(r.len() < 12);
        }
    }

    #[test]
    fn edited_scenarios_are_errors_or_valid_never_panics(
        cuts in proptest::collection::vec((0usize..DEFAULT_SCENARIO.len(), 0usize..40, "\\PC{0,12}"), 1..4)
    ) {
        let s = edit(DEFAULT_SCENARIO, cuts);
        if let Err(e) = Scenario::from_str(&s, "edited.toml", "edited") {
            prop_assert!(e.to_string().contains("edited.toml"), "{}", e);
        }
    }
}
