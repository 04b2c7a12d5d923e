//! JSON objects that keep their keys in the order given: serde_json's map sorts them, and
//! LeRobot's files list their keys (and its `info.json` the features) in an order of their own.

use serde_json::Value;

/// A JSON object that keeps its keys in the order given (serde_json's map sorts them), so
/// `info.json` lists the features as LeRobot does: the dataset's own, then the five defaults.
pub struct Ordered(pub Vec<(&'static str, Entry)>);

pub enum Entry {
    Plain(Value),
    Object(Ordered),
}

impl Ordered {
    /// Pretty, two spaces a level; plain values compact on their key's line.
    pub fn pretty(&self, indent: usize) -> String {
        let pad = "  ".repeat(indent + 1);
        let lines: Vec<String> = self
            .0
            .iter()
            .map(|(key, entry)| {
                let value = match entry {
                    Entry::Plain(v) => v.to_string(),
                    Entry::Object(o) => o.pretty(indent + 1),
                };
                format!("{pad}{}: {value}", Value::from(*key))
            })
            .collect();
        format!("{{\n{}\n{}}}", lines.join(",\n"), "  ".repeat(indent))
    }

    pub fn compact(&self) -> String {
        let items: Vec<String> = self
            .0
            .iter()
            .map(|(key, entry)| {
                let value = match entry {
                    Entry::Plain(v) => v.to_string(),
                    Entry::Object(o) => o.compact(),
                };
                format!("{}:{value}", Value::from(*key))
            })
            .collect();
        format!("{{{}}}", items.join(","))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn info_keeps_lerobots_key_order() {
        let info = Ordered(vec![
            ("codebase_version", Entry::Plain(json!("v3.0"))),
            (
                "features",
                Entry::Object(Ordered(vec![
                    ("b", Entry::Plain(json!(1))),
                    ("a", Entry::Plain(json!(2))),
                ])),
            ),
        ]);
        assert_eq!(
            info.pretty(0),
            "{\n  \"codebase_version\": \"v3.0\",\n  \"features\": {\n    \"b\": 1,\n    \"a\": 2\n  }\n}"
        );
        assert_eq!(
            info.compact(),
            r#"{"codebase_version":"v3.0","features":{"b":1,"a":2}}"#
        );
    }
}
