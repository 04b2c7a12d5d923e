//! `metadata.yaml`, the rosbag2 bag description: written as ROS 2 Humble's rosbag2 writes it
//! (version 5), read for the few fields a reader needs.
//!
//! The reader understands the YAML that rosbag2 (yaml-cpp) and rosbags (ruamel) write: block
//! mappings, block sequences (indented or not), one-line flow sequences, plain, single- and
//! double-quoted scalars. It is no general YAML parser.

use std::fmt::Write as _;

/// One topic line of the metadata.
#[derive(Debug, Clone)]
pub(crate) struct TopicCount<'a> {
    pub name: &'a str,
    pub type_name: &'a str,
    pub message_count: u64,
}

/// A YAML double-quoted scalar (JSON's string syntax is a subset of it).
fn quoted(s: &str) -> String {
    serde_json::Value::String(s.to_owned()).to_string()
}

/// The `metadata.yaml` of a one-file MCAP bag. Times in nanoseconds.
pub(crate) fn render(
    file_name: &str,
    topics: &[TopicCount<'_>],
    starting_time_ns: u64,
    duration_ns: u64,
) -> String {
    let message_count: u64 = topics.iter().map(|t| t.message_count).sum();
    let mut y = String::new();
    // `write!` into a String cannot fail.
    let _ = writeln!(y, "rosbag2_bagfile_information:");
    let _ = writeln!(y, "  version: 5");
    let _ = writeln!(y, "  storage_identifier: mcap");
    let _ = writeln!(y, "  duration:\n    nanoseconds: {duration_ns}");
    let _ = writeln!(
        y,
        "  starting_time:\n    nanoseconds_since_epoch: {starting_time_ns}"
    );
    let _ = writeln!(y, "  message_count: {message_count}");
    let _ = writeln!(y, "  topics_with_message_count:");
    for t in topics {
        let _ = writeln!(y, "    - topic_metadata:");
        let _ = writeln!(y, "        name: {}", quoted(t.name));
        let _ = writeln!(y, "        type: {}", quoted(t.type_name));
        let _ = writeln!(y, "        serialization_format: cdr");
        let _ = writeln!(y, "        offered_qos_profiles: \"\"");
        let _ = writeln!(y, "      message_count: {}", t.message_count);
    }
    let _ = writeln!(y, "  compression_format: \"\"");
    let _ = writeln!(y, "  compression_mode: \"\"");
    let _ = writeln!(y, "  relative_file_paths:\n    - {}", quoted(file_name));
    let _ = writeln!(y, "  files:");
    let _ = writeln!(y, "    - path: {}", quoted(file_name));
    let _ = writeln!(
        y,
        "      starting_time:\n        nanoseconds_since_epoch: {starting_time_ns}"
    );
    let _ = writeln!(y, "      duration:\n        nanoseconds: {duration_ns}");
    let _ = writeln!(y, "      message_count: {message_count}");
    y
}

/// What a reader needs from `metadata.yaml`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BagMetadata {
    /// File names of the storage files, in order (directories stripped, as rosbag2 does).
    pub files: Vec<String>,
}

struct Line<'a> {
    indent: usize,
    text: &'a str,
}

fn lines(yaml: &str) -> Vec<Line<'_>> {
    yaml.lines()
        .filter_map(|l| {
            let text = l.trim_end();
            let trimmed = text.trim_start();
            if trimmed.is_empty() || trimmed.starts_with('#') || trimmed == "---" {
                return None;
            }
            Some(Line {
                indent: text.len() - trimmed.len(),
                text: trimmed,
            })
        })
        .collect()
}

/// A scalar's value: quotes removed, a trailing comment dropped from a plain one.
fn scalar(raw: &str) -> Result<String, String> {
    let raw = raw.trim();
    if raw.starts_with('"') {
        let end = closing_double_quote(raw).ok_or_else(|| format!("unterminated string {raw}"))?;
        return serde_json::from_str::<String>(&raw[..=end]).map_err(|e| format!("bad string {raw}: {e}"));
    }
    if let Some(rest) = raw.strip_prefix('\'') {
        let mut out = String::new();
        let mut chars = rest.chars().peekable();
        while let Some(c) = chars.next() {
            if c == '\'' {
                if chars.peek() == Some(&'\'') {
                    chars.next();
                    out.push('\'');
                } else {
                    return Ok(out);
                }
            } else {
                out.push(c);
            }
        }
        return Err(format!("unterminated string {raw}"));
    }
    let plain = match raw.find(" #") {
        Some(i) => &raw[..i],
        None => raw,
    };
    Ok(plain.trim().to_owned())
}

fn closing_double_quote(raw: &str) -> Option<usize> {
    let mut escaped = false;
    for (i, c) in raw.char_indices().skip(1) {
        match c {
            '\\' if !escaped => escaped = true,
            '"' if !escaped => return Some(i),
            _ => escaped = false,
        }
    }
    None
}

/// `[a, "b", 'c']` on one line.
fn flow_sequence(raw: &str) -> Result<Vec<String>, String> {
    let inner = raw
        .trim()
        .strip_prefix('[')
        .and_then(|r| r.trim_end().strip_suffix(']'))
        .ok_or_else(|| format!("expected a one-line [..] list, found {raw}"))?;
    if inner.trim().is_empty() {
        return Ok(Vec::new());
    }
    // File names with commas inside quotes are not split correctly; rosbag2 never writes
    // flow lists, and rosbags only plain names.
    inner.split(',').map(scalar).collect()
}

/// The value of `key` directly under the mapping whose entries are at `indent`, as the lines
/// from there on.
fn find_key<'a>(lines: &'a [Line<'a>], indent: usize, key: &str) -> Option<(usize, &'a str)> {
    lines.iter().enumerate().find_map(|(i, l)| {
        if l.indent != indent {
            return None;
        }
        let rest = l.text.strip_prefix(key)?.strip_prefix(':')?;
        (rest.is_empty() || rest.starts_with(' ')).then_some((i, rest))
    })
}

/// Parse the fields Saner needs, refusing bags it cannot read.
pub(crate) fn parse(yaml: &str) -> Result<BagMetadata, String> {
    let lines = lines(yaml);
    let (top, rest) =
        find_key(&lines, 0, "rosbag2_bagfile_information").ok_or("no rosbag2_bagfile_information mapping")?;
    if !rest.trim().is_empty() {
        return Err("rosbag2_bagfile_information is not a mapping".into());
    }
    let indent = lines
        .get(top + 1)
        .map(|l| l.indent)
        .filter(|&i| i > 0)
        .ok_or("rosbag2_bagfile_information is empty")?;
    let body = &lines[top + 1..];
    let body: Vec<Line<'_>> = body
        .iter()
        .take_while(|l| l.indent >= indent)
        .map(|l| Line {
            indent: l.indent,
            text: l.text,
        })
        .collect();

    let value = |key: &str| -> Result<Option<String>, String> {
        find_key(&body, indent, key).map(|(_, v)| scalar(v)).transpose()
    };
    match value("storage_identifier")?.as_deref() {
        Some("mcap") => {}
        Some("sqlite3") => return Err(SQLITE3_HINT.into()),
        Some(other) => {
            return Err(format!(
                "storage {other:?} is not supported; Saner reads MCAP bags"
            ));
        }
        None => return Err("no storage_identifier".into()),
    }
    if let Some(mode) = value("compression_mode")?
        && !mode.is_empty()
        && !mode.eq_ignore_ascii_case("none")
    {
        return Err(format!(
            "compression mode {mode:?} is not supported (MCAP's own chunk compression is)"
        ));
    }

    let (at, rest) = find_key(&body, indent, "relative_file_paths").ok_or("no relative_file_paths")?;
    let raw_paths = if rest.trim().is_empty() {
        let mut items = Vec::new();
        for l in &body[at + 1..] {
            let item = match l.text.strip_prefix('-') {
                Some(r) if r.is_empty() || r.starts_with(' ') => r,
                _ => break,
            };
            if l.indent < indent {
                break;
            }
            items.push(scalar(item)?);
        }
        items
    } else {
        flow_sequence(rest)?
    };
    if raw_paths.is_empty() {
        return Err("relative_file_paths lists no file".into());
    }
    let files = raw_paths
        .iter()
        .map(|p| {
            std::path::Path::new(p)
                .file_name()
                .and_then(|n| n.to_str())
                .map(str::to_owned)
                .ok_or_else(|| format!("{p:?} names no file"))
        })
        .collect::<Result<_, _>>()?;
    Ok(BagMetadata { files })
}

/// The storage file names a `metadata.yaml` lists, as [`read_recording`] finds them, or why
/// the bag cannot be read; for checking metadata without a recording folder (fuzzing).
///
/// [`read_recording`]: crate::store::recording::read_recording
/// Why a bag in Humble's default storage is refused, and the two commands that fix it (from
/// rosbag2's Humble documentation: `ros2 bag record -s`, and `ros2 bag convert`, whose `-o`
/// file lists the output bags).
const SQLITE3_HINT: &str = "storage \"sqlite3\" (rosbag2's default on Humble) is not supported; Saner reads MCAP bags. \
Convert this one with `ros2 bag convert -i BAG -o out.yaml`, where out.yaml holds \
`output_bags: [{uri: BAG_mcap, storage_id: mcap}]`, or record the next with `ros2 bag record -s mcap ...`";

pub fn bag_file_names(yaml: &str) -> Result<Vec<String>, String> {
    parse(yaml).map(|meta| meta.files)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn reads_what_it_writes() {
        let topics = [TopicCount {
            name: "/tf",
            type_name: "tf2_msgs/msg/TFMessage",
            message_count: 3,
        }];
        let y = render("rec 'one'_0.mcap", &topics, 10, 20);
        assert_eq!(parse(&y).unwrap().files, ["rec 'one'_0.mcap"]);
        assert!(y.contains("  version: 5\n"));
    }

    #[test]
    fn reads_rosbag2_and_rosbags_styles() {
        // yaml-cpp (rosbag2) style, trimmed.
        let rosbag2 = "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  duration:\n    nanoseconds: 1\n  topics_with_message_count:\n    - topic_metadata:\n        name: /tf\n      message_count: 1\n  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n    - rosbag2_2024_01_01-00_00_00_0.mcap\n    - rosbag2_2024_01_01-00_00_00_1.mcap\n  files:\n    - path: x.mcap\n";
        assert_eq!(
            parse(rosbag2).unwrap().files,
            [
                "rosbag2_2024_01_01-00_00_00_0.mcap",
                "rosbag2_2024_01_01-00_00_00_1.mcap"
            ]
        );
        // ruamel (rosbags) style: sequence items at the key's indentation.
        let rosbags = "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n  relative_file_paths:\n  - bag.mcap\n  starting_time:\n    nanoseconds_since_epoch: 0\n  compression_mode: ''\n";
        assert_eq!(parse(rosbags).unwrap().files, ["bag.mcap"]);
        let flow = "rosbag2_bagfile_information:\n  storage_identifier: 'mcap'\n  relative_file_paths: [a/b.mcap, \"c.mcap\"]\n";
        assert_eq!(parse(flow).unwrap().files, ["b.mcap", "c.mcap"]);
    }

    #[test]
    fn refuses_what_it_cannot_read() {
        let base = "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths:\n    - a.mcap\n";
        assert!(parse(base).is_ok());
        assert!(parse("").is_err());
        assert!(parse("rosbag2_bagfile_information:\n").is_err());
        let sqlite = parse(&base.replace("mcap\n  rel", "sqlite3\n  rel")).unwrap_err();
        assert!(sqlite.contains("sqlite3"), "{sqlite}");
        assert!(
            sqlite.contains("ros2 bag convert") && sqlite.contains("ros2 bag record -s mcap"),
            "the refusal names both fixes: {sqlite}"
        );
        assert!(
            parse(&base.replace("mcap\n  rel", "rosbag_v2\n  rel"))
                .unwrap_err()
                .contains("rosbag_v2")
        );
        assert!(parse(&format!("{base}  compression_mode: FILE\n")).is_err());
        assert!(parse(&base.replace("    - a.mcap\n", "")).is_err());
        assert!(parse(&base.replace("a.mcap", "\"unterminated")).is_err());
        assert!(parse(&base.replace("a.mcap", "..")).is_err());
        assert!(parse("\u{0}\u{1}: [").is_err());
    }
}
