//! Text in messages: echoed values cut to [`MAX_ECHO`] characters with their length,
//! numbers short, and the collection of problems bounded.

use super::limits::{MAX_ECHO, MAX_PROBLEMS};

/// `s` quoted and escaped (`"W 1"`, `"a\nb"`); longer than [`MAX_ECHO`] characters, its
/// start and its length: `"xxxx..." (300 characters)`.
pub fn quote(s: &str) -> String {
    let n = s.chars().count();
    if n <= MAX_ECHO {
        let q = format!("{s:?}");
        if q.chars().count() <= MAX_ECHO + 2 {
            return q;
        }
    }
    let head: String = s.chars().take(MAX_ECHO * 3 / 4).collect();
    let q = format!("{head:?}");
    let q = cut_escaped(&q, MAX_ECHO);
    format!("{}...\" ({n} characters)", &q[..q.len() - 1])
}

/// A quoted, escaped string kept to about `max` characters without splitting an escape.
fn cut_escaped(q: &str, max: usize) -> String {
    if q.chars().count() <= max {
        return q.to_string();
    }
    // Cut at a character boundary that does not fall inside a `\u{...}` or `\x` escape:
    // step back to before the last backslash seen in the tail.
    let mut end = q.char_indices().nth(max).map_or(q.len(), |(i, _)| i);
    if let Some(b) = q[..end].rfind('\\') {
        if end - b < 12 {
            end = b;
        }
    }
    format!("{}\"", &q[..end])
}

/// A number as the user wrote it when short (`-18`, `0.001`), else in exponent form
/// (`1e20`, `1.5e-9`): never hundreds of digits.
pub fn num(v: f64) -> String {
    if v.is_finite() && v != 0.0 && (v.abs() >= 1e7 || v.abs() < 1e-5) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A byte count for a person: `3.2 MB`, `880 kB`, `12 B`.
pub fn bytes(b: f64) -> String {
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else if b >= 1e6 {
        format!("{:.1} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{:.0} kB", b / 1e3)
    } else {
        format!("{b:.0} B")
    }
}

/// The parser's message with long echoed text cut: the source line of its snippet is
/// shown as a window around the error's column (with its length), quoted values longer
/// than [`MAX_ECHO`] characters are cut, and any other line is kept to `3 * MAX_ECHO`.
pub fn clip_parse_message(msg: &str) -> String {
    let lines: Vec<&str> = msg.lines().collect();
    let mut out: Vec<String> = Vec::with_capacity(lines.len());
    let mut i = 0;
    while i < lines.len() {
        if let Some((src, caret)) = lines.get(i + 1).and_then(|c| window_snippet(lines[i], c)) {
            out.push(src);
            out.push(caret);
            i += 2;
            continue;
        }
        out.push(clip_line(lines[i]));
        i += 1;
    }
    out.join("\n")
}

/// A snippet's source line `NN | text` and caret line `   |   ^^^`, cut to a window
/// around the carets when the text is long. `None` if these are not such a pair.
fn window_snippet(src: &str, caret: &str) -> Option<(String, String)> {
    let g = src.find("| ")? + 2;
    let cg = caret.find('|')?;
    if cg + 2 != g || !src[..g - 2].trim().chars().all(|c| c.is_ascii_digit()) {
        return None;
    }
    let marks = caret.get(g..).unwrap_or("");
    if !marks.contains('^') || !marks.chars().all(|c| c == ' ' || c == '^') {
        return None;
    }
    let text: Vec<char> = src[g..].chars().collect();
    if text.len() <= MAX_ECHO {
        return Some((src.to_string(), caret.to_string()));
    }
    let col = marks.chars().position(|c| c == '^').unwrap_or(0);
    let start = col.saturating_sub(MAX_ECHO / 4).min(text.len());
    let end = (start + MAX_ECHO * 3 / 4).min(text.len());
    let lead = if start > 0 { "..." } else { "" };
    let tail = if end < text.len() { "..." } else { "" };
    let shown: String = text[start..end].iter().collect();
    let mark: String = marks
        .chars()
        .skip(start)
        .take(end - start)
        .collect::<String>()
        .trim_end()
        .to_string();
    Some((
        format!(
            "{}{lead}{shown}{tail}   (line of {} characters)",
            &src[..g],
            text.len()
        ),
        format!("{}{}{mark}", &caret[..g], " ".repeat(lead.len())),
    ))
}

/// A line with its long quoted values (`"..."` or `` `...` ``) cut, and kept to
/// `3 * MAX_ECHO` characters.
fn clip_line(line: &str) -> String {
    if line.chars().count() <= MAX_ECHO {
        return line.to_string();
    }
    let mut out = String::new();
    let mut rest = line;
    while let Some(open) = rest.find(['"', '`']) {
        let q = rest.as_bytes()[open] as char;
        out.push_str(&rest[..=open]);
        let after = &rest[open + 1..];
        // The closing quote: the last one on the line for `"` (values may hold quotes),
        // the next one for a backtick.
        let close = if q == '"' {
            after.rfind('"')
        } else {
            after.find('`')
        };
        let Some(close) = close else {
            rest = after;
            continue;
        };
        let inner = &after[..close];
        let n = inner.chars().count();
        if n > MAX_ECHO {
            let head: String = inner.chars().take(MAX_ECHO * 3 / 4).collect();
            out.push_str(&format!("{head}...{q} ({n} characters)"));
        } else {
            out.push_str(inner);
            out.push(q);
        }
        rest = &after[close + 1..];
    }
    out.push_str(rest);
    let n = out.chars().count();
    if n > 3 * MAX_ECHO {
        let head: String = out.chars().take(2 * MAX_ECHO).collect();
        return format!("{head}... (line of {n} characters)");
    }
    out
}

/// The problems found in one file, at most [`MAX_PROBLEMS`] kept; the others counted.
#[derive(Debug, Default)]
pub(crate) struct Problems {
    list: Vec<String>,
    dropped: usize,
}

impl Problems {
    /// Records `path: message`.
    pub(crate) fn push(&mut self, problem: String) {
        if self.list.len() < MAX_PROBLEMS {
            self.list.push(problem);
        } else {
            self.dropped += 1;
        }
    }

    /// Whether nothing was found.
    pub(crate) fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// The messages, with a last line counting those left out.
    pub(crate) fn into_vec(mut self) -> Vec<String> {
        if self.dropped > 0 {
            self.list.push(format!(
                "... and {} more problems (only the first {MAX_PROBLEMS} are shown)",
                self.dropped
            ));
        }
        self.list
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_text_is_quoted_whole_and_long_text_cut_with_its_length() {
        assert_eq!(quote("W1"), "\"W1\"");
        assert_eq!(quote("a,b\n"), "\"a,b\\n\"");
        let q = quote(&"x".repeat(300));
        assert!(q.ends_with("...\" (300 characters)"), "{q}");
        assert!(q.len() < 100, "{q}");
        let q = quote(&"\n".repeat(300));
        assert!(q.len() < 120 && q.contains("(300 characters)"), "{q}");
        let q = quote(&"é".repeat(100));
        assert!(q.contains("(100 characters)"), "{q}");
    }

    #[test]
    fn numbers_are_short() {
        assert_eq!(num(-18.0), "-18");
        assert_eq!(num(0.001), "0.001");
        assert_eq!(num(1e20), "1e20");
        assert_eq!(num(1e300).len(), 5);
        assert_eq!(num(f64::NAN), "NaN");
    }

    #[test]
    fn a_long_snippet_is_windowed_around_its_column() {
        let long = "x".repeat(5000);
        let msg = format!(
            "TOML parse error at line 3, column 8\n  |\n3 | mass = \"{long}\"\n  |        ^^^^^^\ninvalid type: string \"{long}\", expected f64\n"
        );
        let c = clip_parse_message(&msg);
        assert!(c.len() < 600, "{c}");
        assert!(c.contains("(line of 5009 characters)"), "{c}");
        assert!(c.contains("(5000 characters), expected f64"), "{c}");
        let lines: Vec<&str> = c.lines().collect();
        let col = |l: &str, ch: char| l.find(ch).unwrap();
        assert_eq!(col(lines[2], '"'), col(lines[3], '^'), "{c}");
    }
}
