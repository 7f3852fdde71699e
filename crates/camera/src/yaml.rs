//! The subset of YAML that calibration files use: block mappings by indentation, block
//! sequences (`- x`), flow sequences and mappings (`[1, 2]`, `{rows: 3, data: [...]}`),
//! possibly over several lines, plain and quoted scalars, comments, `%YAML` directives,
//! `---` separators and tags (`!!opencv-matrix`, ignored). Written here because the
//! maintained YAML crates are large and `camera_info` needs none of YAML's harder parts.

use crate::error::CameraError;

/// A parsed YAML node.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Node {
    /// A scalar, as written (quotes removed), with its 1-based line.
    Scalar(String, usize),
    /// A sequence.
    Seq(Vec<Node>, usize),
    /// A mapping, in file order.
    Map(Vec<(String, Node)>, usize),
}

impl Node {
    pub(crate) fn line(&self) -> usize {
        match self {
            Node::Scalar(_, l) | Node::Seq(_, l) | Node::Map(_, l) => *l,
        }
    }

    /// The value of `key` in a mapping.
    pub(crate) fn get(&self, key: &str) -> Option<&Node> {
        match self {
            Node::Map(entries, _) => entries.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }
}

fn syntax(line: usize, message: impl Into<String>) -> CameraError {
    CameraError::CalibrationSyntax {
        line,
        message: message.into(),
    }
}

/// Strip a comment that starts at `#` outside quotes (at the line start or after a space).
fn strip_comment(s: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut prev = ' ';
    for (i, c) in s.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && prev.is_whitespace() => return &s[..i],
            None => {}
        }
        prev = c;
    }
    s
}

/// Remove tags (`!!foo`, `!foo`) from the start of a value.
fn strip_tag(s: &str) -> &str {
    let t = s.trim_start();
    if t.starts_with('!') {
        match t.find(char::is_whitespace) {
            Some(i) => t[i..].trim_start(),
            None => "",
        }
    } else {
        t
    }
}

struct Line {
    indent: usize,
    text: String,
    number: usize,
}

fn bracket_depth(s: &str) -> i64 {
    let mut depth = 0i64;
    let mut quote: Option<char> = None;
    for c in s.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                '"' | '\'' => quote = Some(c),
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                _ => {}
            },
        }
    }
    depth
}

fn logical_lines(text: &str) -> Result<Vec<Line>, CameraError> {
    let mut out: Vec<Line> = Vec::new();
    let mut pending: Option<(Line, i64)> = None;
    for (i, raw) in text.lines().enumerate() {
        let number = i + 1;
        let no_comment = strip_comment(raw);
        if let Some((mut line, depth)) = pending.take() {
            line.text.push(' ');
            line.text.push_str(no_comment.trim());
            let depth = depth + bracket_depth(no_comment);
            if depth > 0 {
                pending = Some((line, depth));
            } else {
                out.push(line);
            }
            continue;
        }
        let trimmed = no_comment.trim_end();
        if trimmed.trim().is_empty() {
            continue;
        }
        let t = trimmed.trim_start();
        if t.starts_with('%') || t == "---" || t == "..." {
            continue;
        }
        if trimmed.contains('\t') && trimmed.starts_with('\t') {
            return Err(syntax(number, "tab used for indentation"));
        }
        let indent = trimmed.len() - t.len();
        let line = Line {
            indent,
            text: t.to_string(),
            number,
        };
        let depth = bracket_depth(t);
        if depth > 0 {
            pending = Some((line, depth));
        } else {
            out.push(line);
        }
    }
    if let Some((line, _)) = pending {
        return Err(syntax(line.number, "unclosed '[' or '{'"));
    }
    Ok(out)
}

/// Parse a document into its root node (an empty document is an empty mapping).
pub(crate) fn parse(text: &str) -> Result<Node, CameraError> {
    let lines = logical_lines(text)?;
    if lines.is_empty() {
        return Ok(Node::Map(Vec::new(), 1));
    }
    let mut pos = 0;
    let indent = lines[0].indent;
    let node = parse_block(&lines, &mut pos, indent)?;
    if pos < lines.len() {
        return Err(syntax(lines[pos].number, "unexpected indentation"));
    }
    Ok(node)
}

/// Split `key: rest` at the first `: ` (or a trailing `:`) outside quotes and brackets.
fn split_key(s: &str) -> Option<(&str, &str)> {
    let bytes = s.as_bytes();
    let mut quote: Option<u8> = None;
    let mut depth = 0i32;
    for i in 0..bytes.len() {
        let c = bytes[i];
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None => match c {
                b'"' | b'\'' => quote = Some(c),
                b'[' | b'{' => depth += 1,
                b']' | b'}' => depth -= 1,
                b':' if depth == 0 && (i + 1 == bytes.len() || bytes[i + 1] == b' ') => {
                    return Some((s[..i].trim(), s[i + 1..].trim()));
                }
                _ => {}
            },
        }
    }
    None
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    if s.len() >= 2
        && ((s.starts_with('"') && s.ends_with('"')) || (s.starts_with('\'') && s.ends_with('\'')))
    {
        s[1..s.len() - 1].to_string()
    } else {
        s.to_string()
    }
}

fn parse_block(lines: &[Line], pos: &mut usize, indent: usize) -> Result<Node, CameraError> {
    let first = &lines[*pos];
    if first.text == "-" || first.text.starts_with("- ") {
        let mut items = Vec::new();
        let line0 = first.number;
        while *pos < lines.len() && lines[*pos].indent == indent {
            let l = &lines[*pos];
            if !(l.text == "-" || l.text.starts_with("- ")) {
                break;
            }
            let rest = l.text[1..].trim();
            *pos += 1;
            if rest.is_empty() {
                if *pos < lines.len() && lines[*pos].indent > indent {
                    let child_indent = lines[*pos].indent;
                    items.push(parse_block(lines, pos, child_indent)?);
                } else {
                    items.push(Node::Scalar(String::new(), l.number));
                }
            } else {
                items.push(parse_inline(rest, l.number)?);
            }
        }
        return Ok(Node::Seq(items, line0));
    }
    let mut entries = Vec::new();
    let line0 = first.number;
    while *pos < lines.len() && lines[*pos].indent == indent {
        let l = &lines[*pos];
        let Some((key, rest)) = split_key(&l.text) else {
            return Err(syntax(
                l.number,
                format!("expected 'key: value', got '{}'", l.text),
            ));
        };
        let key = unquote(key);
        let rest = strip_tag(rest);
        *pos += 1;
        let value = if rest.is_empty() {
            if *pos < lines.len() && lines[*pos].indent > indent {
                let child_indent = lines[*pos].indent;
                parse_block(lines, pos, child_indent)?
            } else if *pos < lines.len()
                && lines[*pos].indent == indent
                && lines[*pos].text.starts_with('-')
            {
                parse_block(lines, pos, indent)?
            } else {
                Node::Scalar(String::new(), l.number)
            }
        } else {
            parse_inline(rest, l.number)?
        };
        entries.push((key, value));
    }
    if *pos < lines.len() && lines[*pos].indent > indent {
        return Err(syntax(lines[*pos].number, "unexpected indentation"));
    }
    Ok(Node::Map(entries, line0))
}

fn parse_inline(s: &str, line: usize) -> Result<Node, CameraError> {
    let s = strip_tag(s);
    if s.starts_with('[') || s.starts_with('{') {
        let chars: Vec<char> = s.chars().collect();
        let mut i = 0;
        let node = parse_flow(&chars, &mut i, line)?;
        skip_ws(&chars, &mut i);
        if i != chars.len() {
            return Err(syntax(
                line,
                format!("trailing text after flow value: '{s}'"),
            ));
        }
        Ok(node)
    } else {
        Ok(Node::Scalar(unquote(s), line))
    }
}

fn skip_ws(c: &[char], i: &mut usize) {
    while *i < c.len() && c[*i].is_whitespace() {
        *i += 1;
    }
}

fn parse_flow(c: &[char], i: &mut usize, line: usize) -> Result<Node, CameraError> {
    skip_ws(c, i);
    match c.get(*i) {
        Some('[') => {
            *i += 1;
            let mut items = Vec::new();
            loop {
                skip_ws(c, i);
                match c.get(*i) {
                    Some(']') => {
                        *i += 1;
                        return Ok(Node::Seq(items, line));
                    }
                    None => return Err(syntax(line, "unclosed '['")),
                    _ => {}
                }
                items.push(parse_flow(c, i, line)?);
                skip_ws(c, i);
                match c.get(*i) {
                    Some(',') => *i += 1,
                    Some(']') => {}
                    _ => return Err(syntax(line, "expected ',' or ']' in a sequence")),
                }
            }
        }
        Some('{') => {
            *i += 1;
            let mut entries = Vec::new();
            loop {
                skip_ws(c, i);
                match c.get(*i) {
                    Some('}') => {
                        *i += 1;
                        return Ok(Node::Map(entries, line));
                    }
                    None => return Err(syntax(line, "unclosed '{'")),
                    _ => {}
                }
                let start = *i;
                while *i < c.len() && c[*i] != ':' && c[*i] != ',' && c[*i] != '}' {
                    *i += 1;
                }
                if c.get(*i) != Some(&':') {
                    return Err(syntax(line, "expected 'key: value' in a mapping"));
                }
                let key: String = c[start..*i].iter().collect();
                *i += 1;
                let value = parse_flow(c, i, line)?;
                entries.push((unquote(&key), value));
                skip_ws(c, i);
                match c.get(*i) {
                    Some(',') => *i += 1,
                    Some('}') => {}
                    _ => return Err(syntax(line, "expected ',' or '}' in a mapping")),
                }
            }
        }
        Some(&q) if q == '"' || q == '\'' => {
            *i += 1;
            let start = *i;
            while *i < c.len() && c[*i] != q {
                *i += 1;
            }
            if *i >= c.len() {
                return Err(syntax(line, "unclosed quote"));
            }
            let s: String = c[start..*i].iter().collect();
            *i += 1;
            Ok(Node::Scalar(s, line))
        }
        Some(_) => {
            let start = *i;
            while *i < c.len() && !matches!(c[*i], ',' | ']' | '}') {
                *i += 1;
            }
            let s: String = c[start..*i].iter().collect();
            Ok(Node::Scalar(strip_tag(s.trim()).to_string(), line))
        }
        None => Err(syntax(line, "missing value")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_and_flow() {
        let doc = "%YAML:1.0\n---\na: 1 # comment\nb:\n  rows: 3\n  data: [1, 2,\n    3]\nc: {x: 1, y: [2, 3]}\nd:\n- 4\n- 5\nname: \"left # cam\"\n";
        let n = parse(doc).unwrap();
        assert_eq!(n.get("a"), Some(&Node::Scalar("1".into(), 3)));
        let b = n.get("b").unwrap();
        match b.get("data").unwrap() {
            Node::Seq(items, _) => assert_eq!(items.len(), 3),
            other => panic!("{other:?}"),
        }
        assert!(matches!(n.get("c").unwrap().get("y"), Some(Node::Seq(v, _)) if v.len() == 2));
        assert!(matches!(n.get("d"), Some(Node::Seq(v, _)) if v.len() == 2));
        assert_eq!(n.get("name"), Some(&Node::Scalar("left # cam".into(), 12)));
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse("a: 1\nb: [1, 2\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let e = parse("a: 1\nnot a mapping\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
    }
}
