//! `--set key.path=value` overrides, applied to the TOML text before parsing so that an override
//! is validated exactly like a value written in the file.
use super::ConfigError;

/// Applies each `key.path=value`. The value is read as a TOML value (`90`, `"realistic"`,
/// `[1.0, 2.0]`, `true`); anything that is not valid TOML is taken as a string, so
/// `--set airframe.model=realistic` works without shell quoting.
pub fn apply_overrides(text: &str, overrides: &[String]) -> Result<String, ConfigError> {
    if overrides.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: toml_edit::DocumentMut =
        text.parse()
            .map_err(|e: toml_edit::TomlError| ConfigError::Override {
                assignment: "(base config)".into(),
                reason: e.to_string(),
            })?;
    for assignment in overrides {
        let fail = |reason: String| ConfigError::Override {
            assignment: assignment.clone(),
            reason,
        };
        let (key, raw) = assignment
            .split_once('=')
            .ok_or_else(|| fail("expected KEY=VALUE, for example mission.assign_at_s=90".into()))?;
        let key = key.trim();
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty() || p.contains('[')) {
            return Err(fail(format!(
                "`{key}` is not a dotted key path like control.lookahead_m"
            )));
        }
        let value = parse_value(raw.trim());
        let (last, tables) = parts.split_last().expect("split always yields one part");
        let mut table = doc.as_table_mut() as &mut dyn toml_edit::TableLike;
        for part in tables {
            let entry = table
                .entry(part)
                .or_insert(toml_edit::Item::Table(toml_edit::Table::new()));
            table = entry.as_table_like_mut().ok_or_else(|| {
                fail(format!(
                    "`{part}` holds a value, not a table, so `{key}` cannot be set"
                ))
            })?;
        }
        table.insert(last, toml_edit::Item::Value(value));
    }
    Ok(doc.to_string())
}

/// Points `problems` found in the overridden text back at their source: lines are re-read from
/// the original `text` (an override that adds a key shifts every later line of the edited text),
/// and a problem with a value that came from `--set` says so instead of naming a line of the
/// file it is not in.
pub(super) fn attribute_problems(
    text: &str,
    overrides: &[String],
    problems: &mut [super::Problem],
) {
    if overrides.is_empty() {
        return;
    }
    super::locate::attach_lines(text, problems);
    for problem in problems.iter_mut() {
        // The last override of a key wins, as in apply_overrides.
        let source = overrides.iter().rev().find(|assignment| {
            let key = assignment.split_once('=').map_or("", |(k, _)| k.trim());
            !key.is_empty()
                && problem
                    .key
                    .strip_prefix(key)
                    .is_some_and(|rest| rest.is_empty() || rest.starts_with(['.', '[']))
        });
        if let Some(assignment) = source {
            problem.line = None;
            problem.value = format!("{} (from --set {assignment})", problem.value);
        }
    }
}

fn parse_value(raw: &str) -> toml_edit::Value {
    raw.parse::<toml_edit::Value>()
        .unwrap_or_else(|_| toml_edit::Value::from(raw))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_numbers_strings_arrays_and_new_tables() {
        let text = "[a]\nx = 1\n";
        let out = apply_overrides(
            text,
            &[
                "a.x=2.5".into(),
                "a.name=realistic".into(),
                "b.c.list=[1, 2]".into(),
                "a.flag=true".into(),
            ],
        )
        .unwrap();
        let v: toml::Value = toml::from_str(&out).unwrap();
        assert_eq!(v["a"]["x"].as_float(), Some(2.5));
        assert_eq!(v["a"]["name"].as_str(), Some("realistic"));
        assert_eq!(v["b"]["c"]["list"].as_array().unwrap().len(), 2);
        assert_eq!(v["a"]["flag"].as_bool(), Some(true));
    }

    #[test]
    fn rejects_malformed_assignments_with_guidance() {
        let err = apply_overrides("[a]\nx = 1\n", &["a.x".into()]).unwrap_err();
        assert!(err.to_string().contains("expected KEY=VALUE"), "{err}");
        let err = apply_overrides("[a]\nx = 1\n", &["a.x.y=3".into()]).unwrap_err();
        assert!(err.to_string().contains("holds a value"), "{err}");
    }
}
