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

/// A better message for a TOML error inside `[mission]`, or None to keep toml's.
///
/// `Mission` and the shapes, costs and paths inside it are internally tagged enums, which serde
/// reads through a buffer that drops source positions: toml then blames every error in the
/// mission on the `[mission]` header, and a type error does not say which key holds the bad
/// value. Re-reading the mission table straight into the variant its `kind` names keeps the
/// positions of its own fields; an unknown field inside a nested tagged table (which toml still
/// blames on that table's header) is then looked up by name.
pub(super) fn refine_syntax_error(text: &str, error: &toml::de::Error) -> Option<String> {
    let doc = text.parse::<toml_edit::ImDocument<String>>().ok()?;
    // Only an error toml blamed on the mission header is the mission's; another one comes first.
    let blames_mission = error
        .span()
        .is_some_and(|span| text[span.start..].starts_with("[mission]"));
    let probe = if blames_mission {
        probe_mission(text, &doc)
    } else {
        None
    };
    let error = probe.as_ref().unwrap_or(error);
    if let Some(better) = locate_unknown_field(text, &doc, error) {
        return Some(better);
    }
    probe.map(|e| e.to_string().trim_end().to_string())
}

// Read only for the errors their deserialisation raises.
#[allow(dead_code)]
#[derive(serde::Deserialize)]
struct FormationProbe {
    mission: super::schema::FormationMission,
}

#[allow(dead_code)]
#[derive(serde::Deserialize)]
struct FollowProbe {
    mission: super::schema::FollowPathMission,
}

/// The error of reading `[mission]` as the variant named by its `kind`, with `kind` blanked out
/// of the text (spaces, so that every other position stays where it was). None when the mission
/// reads fine that way, or is not a `[mission]` table with a string `kind`.
fn probe_mission(text: &str, doc: &toml_edit::ImDocument<String>) -> Option<toml::de::Error> {
    let mission = doc.get("mission")?.as_table()?;
    let kind_key = mission.key("kind")?.span()?;
    let kind_item = mission.get("kind")?;
    let kind_value = kind_item.span()?;
    let mut probe = text.to_string();
    probe.replace_range(
        kind_key.start..kind_value.end,
        &" ".repeat(kind_value.end - kind_key.start),
    );
    let result = match kind_item.as_str()? {
        "formation" => toml::from_str::<FormationProbe>(&probe).map(|_| ()),
        "follow_path" => toml::from_str::<FollowProbe>(&probe).map(|_| ()),
        _ => return None,
    };
    result.err()
}

/// For "unknown field `x`" blamed on a `[table]` header: the line of `x` in that table (or, if
/// not there, in the tables below it), quoted.
fn locate_unknown_field(
    text: &str,
    doc: &toml_edit::ImDocument<String>,
    error: &toml::de::Error,
) -> Option<String> {
    let message = error.message();
    let name = message.strip_prefix("unknown field `")?.split('`').next()?;
    let span = error.span()?;
    let header = text[span.start..].strip_prefix('[')?;
    let header = header.trim_start_matches('[');
    let path: Vec<&str> = header[..header.find(']')?]
        .split('.')
        .map(|p| p.trim().trim_matches('"'))
        .collect();
    let mut item = doc.as_item();
    for part in &path {
        item = item.get(part)?;
    }
    let key_span = find_key(item, name)?;
    let line = text[..key_span.start].matches('\n').count() + 1;
    let quoted = text.lines().nth(line - 1).unwrap_or("").trim_end();
    Some(format!(
        "TOML parse error at line {line}: {message} (in [{}])\n{line:>4} | {quoted}",
        path.join(".")
    ))
}

/// Span of key `name` in `item`'s own table, else in its sub-tables, breadth first.
fn find_key(item: &toml_edit::Item, name: &str) -> Option<std::ops::Range<usize>> {
    let mut level = vec![item];
    while !level.is_empty() {
        let mut next = Vec::new();
        for item in level {
            let Some(table) = item.as_table_like() else {
                continue;
            };
            if let Some((key, _)) = table.get_key_value(name) {
                if let Some(span) = key.span() {
                    return Some(span);
                }
            }
            next.extend(
                table
                    .iter()
                    .map(|(_, child)| child)
                    .filter(|child| child.is_table_like()),
            );
        }
        level = next;
    }
    None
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
