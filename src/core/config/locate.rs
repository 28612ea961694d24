//! Maps a dotted key (`mission.start_positions[2]`) back to its line in the source text, so that a
//! validation message can say where to look.
use super::Problem;

pub(super) fn attach_lines(text: &str, problems: &mut [Problem]) {
    let Ok(doc) = text.parse::<toml_edit::ImDocument<String>>() else {
        return;
    };
    for problem in problems.iter_mut() {
        problem.line = line_of_key(&doc, text, &problem.key);
    }
}

fn line_of_key(doc: &toml_edit::ImDocument<String>, text: &str, key: &str) -> Option<usize> {
    let mut item: &toml_edit::Item = doc.as_item();
    let mut best_span = None;
    for part in key.split('.') {
        let (name, indices) = split_indices(part);
        let next = match item {
            toml_edit::Item::Table(t) => t.get(name),
            toml_edit::Item::Value(toml_edit::Value::InlineTable(t)) => {
                t.get(name).map(|_| &item[name])
            }
            toml_edit::Item::ArrayOfTables(_) => None,
            _ => None,
        }?;
        item = next;
        best_span = item.span().or(best_span);
        for index in indices {
            match item.get(index) {
                Some(child) => {
                    item = child;
                    best_span = item.span().or(best_span);
                }
                None => break,
            }
        }
    }
    best_span.map(|span| text[..span.start].matches('\n').count() + 1)
}

/// `start_positions[2][0]` → ("start_positions", [2, 0]).
fn split_indices(part: &str) -> (&str, Vec<usize>) {
    let name_end = part.find('[').unwrap_or(part.len());
    let indices = part[name_end..]
        .split(['[', ']'])
        .filter(|s| !s.is_empty())
        .filter_map(|s| s.parse().ok())
        .collect();
    (&part[..name_end], indices)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_lines_of_nested_keys_and_array_elements() {
        let text = "[a]\nx = 1\n\n[b.c]\nlist = [\n  [1, 2],\n  [3, 4],\n]\n";
        let doc = text.parse::<toml_edit::ImDocument<String>>().unwrap();
        assert_eq!(line_of_key(&doc, text, "a.x"), Some(2));
        assert_eq!(line_of_key(&doc, text, "b.c.list[1]"), Some(7));
        assert_eq!(line_of_key(&doc, text, "b.c.list"), Some(5));
        assert_eq!(line_of_key(&doc, text, "a.missing"), None);
    }
}
