//! The README's parameter table ("The control law and its parameters") names every
//! parameter a scenario's `[params]` takes, so that a user reading it sees each
//! knob there is. A row may name several, as `max_step_forward` / `_backward`: a
//! name that starts with `_` takes the first name's stem up to its last `_`.

use std::collections::BTreeSet;

fn table_names(readme: &str) -> BTreeSet<String> {
    let section = readme
        .split("## The control law and its parameters")
        .nth(1)
        .expect("the README has its parameter section")
        .split("\n## ")
        .next()
        .unwrap_or_default();
    let mut names = BTreeSet::new();
    for row in section.lines().filter(|l| l.starts_with("| `")) {
        let first_cell = row.split('|').nth(1).unwrap_or_default();
        let spans: Vec<&str> = first_cell.split('`').skip(1).step_by(2).collect();
        let Some(first) = spans.first() else { continue };
        let stem = first.rsplit_once('_').map_or(*first, |(s, _)| s);
        for s in &spans {
            names.insert(if s.starts_with('_') {
                format!("{stem}{s}")
            } else {
                s.to_string()
            });
        }
    }
    names
}

#[test]
fn the_readme_names_every_parameter() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md"))
        .expect("read README.md");
    let named = table_names(&readme);
    let params = serde_json::to_value(socioform_core::Params::paper()).expect("params");
    let keys: Vec<&String> = params.as_object().expect("an object").keys().collect();
    assert!(keys.len() > 20, "the parameters: {keys:?}");
    let missing: Vec<&&String> = keys.iter().filter(|k| !named.contains(**k)).collect();
    assert!(
        missing.is_empty(),
        "the README's parameter table lacks {missing:?} (it names {named:?})"
    );
}
