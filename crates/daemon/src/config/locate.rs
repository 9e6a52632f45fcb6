//! Finding where in a TOML file a key is, so that every config error names the file, the key and the line.

use std::ops::Range;

use toml::de::{DeTable, DeValue};

/// A place in a TOML source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    /// Dotted key path (`ekf.gate_chi2`, `plan.steps[2].kind`), empty for the whole document.
    pub key: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
}

/// 1-based (line, column) of a byte offset.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = src.get(..offset).unwrap_or(src);
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.len(), |nl| before.len() - nl - 1)
        + 1;
    (line, column)
}

/// The deepest key whose key or value span contains `span`, with its line.
pub fn place_of_span(src: &str, span: Range<usize>) -> Place {
    let (line, column) = line_col(src, span.start);
    let key = match DeTable::parse(src) {
        Ok(root) => {
            let mut path = Vec::new();
            let mut best = String::new();
            walk_table(root.get_ref(), &span, &mut path, &mut best);
            best
        }
        Err(_) => String::new(),
    };
    Place { key, line, column }
}

fn contains(outer: &Range<usize>, inner: &Range<usize>) -> bool {
    outer.start <= inner.start && inner.end <= outer.end.max(outer.start + 1)
}

fn walk_table(table: &DeTable<'_>, span: &Range<usize>, path: &mut Vec<String>, best: &mut String) {
    for (k, v) in table.iter() {
        let key_span = k.span();
        let val_span = v.span();
        if contains(&key_span, span) || contains(&val_span, span) {
            path.push(k.get_ref().to_string());
            *best = join(path);
            walk_value(v.get_ref(), span, path, best);
            path.pop();
        } else if let DeValue::Table(t) = v.get_ref() {
            // Standard tables (`[a.b]`) have spans only for their header; look inside all the same.
            path.push(k.get_ref().to_string());
            walk_table(t, span, path, best);
            path.pop();
        } else if let DeValue::Array(a) = v.get_ref() {
            path.push(k.get_ref().to_string());
            for (i, item) in a.iter().enumerate() {
                if let DeValue::Table(t) = item.get_ref() {
                    path.push(format!("[{i}]"));
                    if contains(&item.span(), span) {
                        *best = join(path);
                    }
                    walk_table(t, span, path, best);
                    path.pop();
                }
            }
            path.pop();
        }
    }
}

fn walk_value(value: &DeValue<'_>, span: &Range<usize>, path: &mut Vec<String>, best: &mut String) {
    match value {
        DeValue::Table(t) => walk_table(t, span, path, best),
        DeValue::Array(a) => {
            for (i, item) in a.iter().enumerate() {
                if contains(&item.span(), span) {
                    path.push(format!("[{i}]"));
                    *best = join(path);
                    walk_value(item.get_ref(), span, path, best);
                    path.pop();
                }
            }
        }
        _ => {}
    }
}

fn join(path: &[String]) -> String {
    let mut s = String::new();
    for p in path {
        if !s.is_empty() && !p.starts_with('[') {
            s.push('.');
        }
        s.push_str(p);
    }
    s
}

/// The line of a dotted key path (as `place_of_span` writes them), if the key is in the file.
pub fn place_of_key(src: &str, key: &str) -> Option<Place> {
    let root = DeTable::parse(src).ok()?;
    let mut table: &DeTable<'_> = root.get_ref();
    let mut span = None;
    let parts = split_key(key);
    for (n, part) in parts.iter().enumerate() {
        let (name, index) = part;
        let (k, v) = table.iter().find(|(k, _)| k.get_ref() == name)?;
        span = Some(if n + 1 == parts.len() { k.span() } else { v.span() });
        let mut value = v.get_ref();
        if let Some(i) = index {
            let DeValue::Array(a) = value else { return None };
            let item = a.get(*i)?;
            span = Some(item.span());
            value = item.get_ref();
        }
        if n + 1 < parts.len() {
            let DeValue::Table(t) = value else { return None };
            table = t;
        }
    }
    let span = span?;
    let (line, column) = line_col(src, span.start);
    Some(Place {
        key: key.to_string(),
        line,
        column,
    })
}

fn split_key(key: &str) -> Vec<(String, Option<usize>)> {
    key.split('.')
        .map(|part| match part.find('[') {
            Some(i) => {
                let idx = part[i + 1..].trim_end_matches(']').parse().ok();
                (part[..i].to_string(), idx)
            }
            None => (part.to_string(), None),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const SRC: &str = "preset = \"default\"\n\n[radar]\ncli_port = \"/dev/x\"\n\n[plan]\n[[plan.steps]]\nkind = \"turn\"\n[[plan.steps]]\nkind = \"straight\"\nspeed = 2\n";

    #[test]
    fn line_col_counts_from_one() {
        assert_eq!(line_col(SRC, 0), (1, 1));
        let off = SRC.find("cli_port").unwrap();
        assert_eq!(line_col(SRC, off), (4, 1));
    }

    #[test]
    fn span_inside_a_value_names_its_key() {
        let off = SRC.find("\"/dev/x\"").unwrap();
        let p = place_of_span(SRC, off..off + 8);
        assert_eq!(p.key, "radar.cli_port");
        assert_eq!(p.line, 4);
    }

    #[test]
    fn key_in_an_array_of_tables_is_found() {
        let p = place_of_key(SRC, "plan.steps[1].speed").unwrap();
        assert_eq!(p.line, 11);
        let off = SRC.rfind("2\n").unwrap();
        assert_eq!(place_of_span(SRC, off..off + 1).key, "plan.steps[1].speed");
    }
}
