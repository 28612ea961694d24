//! The layers of `src/` depend one way: core ← roles ← engine ← output/report/live ← fleet ←
//! cli/bench/experiments. A module may name its own layer's siblings only where listed below,
//! and never a layer above it. This test reads every source file and fails on the first path
//! (`crate::X`, in code or in a doc link) that breaks the order.
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Each top-level module of `src/` and its layer, lowest first.
const LAYERS: [(&str, u32); 11] = [
    ("core", 0),
    ("roles", 1),
    ("engine", 2),
    ("output", 3),
    ("report", 3),
    ("live", 3),
    ("fleet", 4),
    ("cli", 5),
    ("bench", 5),
    ("experiments", 5),
    ("lib.rs", 6),
];

/// Same-layer dependencies that are allowed: (from, to).
const SAME_LAYER: [(&str, &str); 3] =
    [("live", "output"), ("cli", "bench"), ("cli", "experiments")];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// Every `crate::NAME` in `text` whose NAME is a top-level module.
fn named_modules<'a>(text: &'a str, layers: &BTreeMap<&str, u32>) -> Vec<(usize, &'a str)> {
    let mut found = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut rest = line;
        while let Some(at) = rest.find("crate::") {
            let tail = &rest[at + "crate::".len()..];
            let end = tail
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(tail.len());
            let name = &tail[..end];
            if layers.contains_key(name) {
                found.push((n + 1, name));
            }
            rest = &tail[end..];
        }
    }
    found
}

/// The violations in the tree under `src`: "file:line names X" for each forbidden path.
fn violations(src: &Path) -> Vec<String> {
    let layers: BTreeMap<&str, u32> = LAYERS.into_iter().collect();
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.sort();
    let mut found = Vec::new();
    for file in files {
        let relative = file.strip_prefix(src).unwrap();
        let top = relative
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_str()
            .unwrap()
            .trim_end_matches(".rs")
            .to_string();
        let top = if top == "lib" {
            "lib.rs".to_string()
        } else {
            top
        };
        let Some(&layer) = layers.get(top.as_str()) else {
            found.push(format!(
                "{}: a top-level module the layer table does not know",
                relative.display()
            ));
            continue;
        };
        let text = std::fs::read_to_string(&file).unwrap();
        for (line, name) in named_modules(&text, &layers) {
            let other = layers[name];
            let allowed = name == top
                || other < layer
                || (other == layer && SAME_LAYER.contains(&(top.as_str(), name)));
            if !allowed {
                found.push(format!(
                    "src/{}:{line} names crate::{name} (layer {other}) from {top} (layer {layer})",
                    relative.display()
                ));
            }
        }
    }
    found
}

#[test]
fn layers_depend_one_way() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let found = violations(&src);
    assert!(found.is_empty(), "layering broken:\n{}", found.join("\n"));
}

#[test]
fn the_check_catches_an_upward_path() {
    let dir = tempfile::tempdir().unwrap();
    let core = dir.path().join("core");
    std::fs::create_dir_all(&core).unwrap();
    std::fs::write(core.join("a.rs"), "use crate::core::x;\n").unwrap();
    assert!(violations(dir.path()).is_empty());
    std::fs::write(
        core.join("b.rs"),
        "//! see [`crate::output::run_dir`]\nfn f() { crate::roles::plant::x(); }\n",
    )
    .unwrap();
    let found = violations(dir.path());
    assert_eq!(found.len(), 2, "{found:?}");
    assert!(
        found[0].contains("core/b.rs:1 names crate::output"),
        "{found:?}"
    );
    assert!(
        found[1].contains("core/b.rs:2 names crate::roles"),
        "{found:?}"
    );
    std::fs::write(dir.path().join("live.rs"), "use crate::output::tail;\n").unwrap();
    std::fs::write(dir.path().join("output.rs"), "use crate::live::x;\n").unwrap();
    let found = violations(dir.path());
    assert_eq!(found.len(), 3, "{found:?}");
    assert!(
        found[2].contains("src/output.rs:1 names crate::live"),
        "{found:?}"
    );
}
