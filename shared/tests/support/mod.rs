//! Scenario text for the tests: the default scenario edited, and generated lists.
#![allow(dead_code)]

use float_shared::scenario::{Scenario, DEFAULT_SCENARIO};

/// The default scenario with the first `from` replaced by `to` (which must be there).
pub fn edit(from: &str, to: &str) -> String {
    edits(&[(from, to)])
}

/// The default scenario with each first `from` replaced by its `to`, in order.
pub fn edits(pairs: &[(&str, &str)]) -> String {
    let mut s = DEFAULT_SCENARIO.to_string();
    for (from, to) in pairs {
        assert!(s.contains(from), "fixture text {from:?} not found");
        s = s.replacen(from, to, 1);
    }
    s
}

/// The default scenario up to its first step, with `steps` after it.
pub fn with_steps(text: &str, steps: &str) -> String {
    let cut = text.find("[[step]]").expect("a step");
    text[..cut].to_string() + steps
}

/// The default sequence's steps (from the first `[[step]]`).
pub fn default_steps() -> &'static str {
    &DEFAULT_SCENARIO[DEFAULT_SCENARIO.find("[[step]]").unwrap()..]
}

/// Parses `text` as `x.toml`; panics with the message if it is refused.
pub fn accepted(text: &str) -> Scenario {
    Scenario::from_str(text, "x.toml", "x").unwrap_or_else(|e| panic!("refused:\n{e}"))
}

/// The message of a refused `text` (parsed as `x.toml`); panics if it is accepted.
pub fn refused(text: &str) -> String {
    match Scenario::from_str(text, "x.toml", "x") {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    }
}

/// `text` is refused with a message that has every needle, one problem per line, each
/// line naming the file and none longer than a few hundred characters.
pub fn expect_refused(text: &str, needles: &[&str]) -> String {
    let e = refused(text);
    println!("{e}\n");
    for n in needles {
        assert!(e.contains(n), "expected {n:?} in:\n{e}");
    }
    for l in e.lines() {
        assert!(l.starts_with("x.toml: "), "a line without the file: {l}");
        assert!(l.chars().count() < 400, "a long line: {l}");
    }
    e
}

/// `n` `[[step]]` waits of `d` seconds.
pub fn waits(n: usize, d: f64) -> String {
    (0..n).fold(String::new(), |s, _| {
        s + &format!("[[step]]\ndo = \"wait\"\nduration = {d:?}\n\n")
    })
}

/// A square part `side` m wide of `mass` kg, uniform (its inertia `m side^2 / 6`), named
/// `name`, grasped at its centre, with an outline of `vertices` points on its square
/// (at least 4) and `features` features at its centre.
pub fn square_part(name: &str, side: f64, mass: f64, vertices: usize, features: usize) -> String {
    let h = side / 2.0;
    let corners = [[-h, -h], [h, -h], [h, h], [-h, h]];
    let mut pts = Vec::new();
    // The extra vertices along the bottom edge.
    let extra = vertices.saturating_sub(4);
    pts.push(corners[0]);
    for k in 1..=extra {
        pts.push([-h + side * k as f64 / (extra + 1) as f64, -h]);
    }
    pts.extend_from_slice(&corners[1..]);
    let outline = pts
        .iter()
        .map(|[x, y]| format!("[{x:?}, {y:?}]"))
        .collect::<Vec<_>>()
        .join(", ");
    let feats = (0..features)
        .map(|k| format!("{{ name = \"f{k}\", pose = [0.0, 0.0, 0.0] }}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!(
        "[[workpiece]]\nname = \"{name}\"\nmass = {mass:?}\ninertia = {:?}\noutline = [{outline}]\ngrasp = [0.0, 0.0, 0.0]\nfeatures = [{feats}]\n\n",
        mass * side * side / 6.0
    )
}
