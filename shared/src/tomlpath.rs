//! The dotted path of the field a TOML parse error points at, for messages such as
//! `rig.toml: plant.friction: TOML parse error at line 3 ...`.
//!
//! The parser reports a byte span; the path is found from the text: the last table
//! header before the span (`[plant.servo]`, or `[[fault]]` counted as `fault[k]`), the
//! keys of inline tables opened on the line before the span, and the key at or before the
//! span.

/// A parse error's message with the path of its field in front, when one is found.
pub fn describe(text: &str, err: &toml::de::Error) -> String {
    let msg = err.to_string().trim_end().to_string();
    match err.span().and_then(|s| field_path(text, s.start)) {
        Some(p) => format!("{p}: {msg}"),
        None => msg,
    }
}

fn key_of(s: &str) -> Option<String> {
    let k = s.trim().trim_matches('"').trim();
    (!k.is_empty()
        && k.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.'))
    .then(|| k.to_string())
}

/// The dotted path of the key at byte `at` of `text`, if it can be told.
pub fn field_path(text: &str, at: usize) -> Option<String> {
    let mut at = at.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let mut table: Vec<String> = Vec::new();
    let mut arrays: std::collections::BTreeMap<String, usize> = Default::default();
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    for line in text[..line_start].lines() {
        let l = line.split('#').next().unwrap_or("").trim();
        if let Some(h) = l.strip_prefix("[[").and_then(|h| h.strip_suffix("]]")) {
            let h = h.trim().to_string();
            let n = arrays.entry(h.clone()).and_modify(|n| *n += 1).or_insert(0);
            table = vec![format!("{h}[{n}]")];
        } else if let Some(h) = l.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            table = vec![h.trim().to_string()];
        }
    }
    // On the error's line: `key = value`, perhaps with inline tables `{ k = v, ... }`.
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line = &text[line_start..line_end];
    let col = at - line_start;
    let before = &line[..col.min(line.len())];
    let mut path = table;
    let mut rest = before;
    // Keys that open an inline table before the span.
    while let Some(eq) = rest.find('=') {
        let (k, after) = (&rest[..eq], &rest[eq + 1..]);
        let k = k.rsplit([',', '{']).next().unwrap_or(k);
        match after.trim_start().strip_prefix('{') {
            Some(inner) if !inner.contains('}') => {
                path.push(key_of(k)?);
                rest = inner;
            }
            _ => {
                // The span is this key's value.
                path.push(key_of(k)?);
                return Some(path.join("."));
            }
        }
    }
    // The span is at a key itself (an unknown field): the word there.
    let word: String = line[col.min(line.len())..]
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '-' || *c == '"')
        .collect();
    path.push(key_of(&word)?);
    Some(path.join("."))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn path_of(text: &str, at: &str) -> Option<String> {
        field_path(text, text.find(at).unwrap())
    }

    #[test]
    fn paths_of_keys_values_headers_and_inline_tables() {
        let t = "seed = 3\n[plant]\nfriction = 1\n[plant.servo]\nkp = \"x\"\n[[fault]]\nkind = \"a\"\n[[fault]]\nat_s = \"b\"\n[processes]\npsd = { policy = \"retry\" }\n";
        assert_eq!(path_of(t, "3").as_deref(), Some("seed"));
        assert_eq!(path_of(t, "friction").as_deref(), Some("plant.friction"));
        assert_eq!(path_of(t, "\"x\"").as_deref(), Some("plant.servo.kp"));
        assert_eq!(path_of(t, "\"b\"").as_deref(), Some("fault[1].at_s"));
        assert_eq!(
            path_of(t, "\"retry\"").as_deref(),
            Some("processes.psd.policy")
        );
    }

    #[test]
    fn the_parsers_error_gets_its_path() {
        let t = "[plant]\nfriction = 1.0\n";
        let e = toml::from_str::<crate::rig::RigConfig>(t).unwrap_err();
        assert!(
            describe(t, &e).starts_with("plant.friction: "),
            "{}",
            describe(t, &e)
        );
    }
}
