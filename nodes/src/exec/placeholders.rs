//! The placeholders of `exec` arguments. Only `{out}` and `{in.PORT}` are special; any
//! other text, braces included (awk programs, JSON), is passed through untouched.

/// A piece of an argument.
#[derive(Debug, PartialEq, Eq)]
pub enum Piece<'a> {
    /// Literal text.
    Text(&'a str),
    /// `{out}`.
    Out,
    /// `{in.PORT}`.
    Input(&'a str),
}

fn is_port_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// Splits an argument into literal text and placeholders.
pub fn parse_arg(arg: &str) -> Vec<Piece<'_>> {
    let mut out = Vec::new();
    let mut text_start = 0;
    let mut i = 0;
    let bytes = arg.as_bytes();
    while i < bytes.len() {
        if bytes[i] == b'{'
            && let Some(len) = arg[i..].find('}')
        {
            let inner = &arg[i + 1..i + len];
            let piece = if inner == "out" {
                Some(Piece::Out)
            } else {
                inner
                    .strip_prefix("in.")
                    .filter(|p| is_port_name(p))
                    .map(Piece::Input)
            };
            if let Some(p) = piece {
                if text_start < i {
                    out.push(Piece::Text(&arg[text_start..i]));
                }
                out.push(p);
                i += len + 1;
                text_start = i;
                continue;
            }
        }
        i += 1;
    }
    if text_start < arg.len() {
        out.push(Piece::Text(&arg[text_start..]));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_and_literal_braces() {
        assert_eq!(
            parse_arg("wc -w < {in.text}/words.txt > {out}/count.txt"),
            vec![
                Piece::Text("wc -w < "),
                Piece::Input("text"),
                Piece::Text("/words.txt > "),
                Piece::Out,
                Piece::Text("/count.txt"),
            ]
        );
        assert_eq!(parse_arg("{print $1}"), vec![Piece::Text("{print $1}")]);
        assert_eq!(parse_arg("{in.}"), vec![Piece::Text("{in.}")]);
        assert_eq!(parse_arg("{\"a\": 1}"), vec![Piece::Text("{\"a\": 1}")]);
    }
}
