//! A demonstration's labels: which task it shows, which frames are its keyframes, and whether
//! a supervisor accepted it. They live in a small versioned JSON file beside the recording,
//! which is never rewritten; relabelling replaces only this file. The agent and the browser
//! page share this type, so both check a label the same way.

use serde::{Deserialize, Serialize};

pub const LABELS_FORMAT: &str = "saner-demo-labels";
pub const LABELS_VERSION: u32 = 1;
/// Longest task name or author accepted: labels are typed by people, not pasted essays.
const MAX_NAME: usize = 64;
/// More keyframes than any demonstration needs (the paper's have about 15), so that a
/// malformed file cannot make the agent allocate and load thousands of frames.
pub const MAX_KEYFRAMES: usize = 1000;
const MAX_HISTORY: usize = 10_000;

/// What a supervisor decided about a demonstration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Not looked at yet: training uses it, and says so.
    #[default]
    Pending,
    Accepted,
    /// Never trained on; the recording stays.
    Rejected,
}

/// One change to the labels: who, when (RFC 3339, UTC) and what, in words.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelChange {
    pub by: String,
    pub at: String,
    pub what: String,
}

/// The labels of one recording.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Labels {
    pub format: String,
    pub version: u32,
    /// The task's name, e.g. `bottle-to-sink`; `None` until someone names it.
    pub task: Option<String>,
    /// The keyframes' stamps in the recording's clock, in nanoseconds, ascending.
    pub keyframes: Vec<u64>,
    pub verdict: Verdict,
    /// Every change, oldest first; the last says who labelled it as it stands.
    pub history: Vec<LabelChange>,
}

/// Why a labels file was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LabelsError {
    #[error("not a labels file: {0}")]
    Json(String),
    #[error(
        "format {found:?} version {version}; this build reads {LABELS_FORMAT:?} up to version {LABELS_VERSION}"
    )]
    Format { found: String, version: u32 },
    #[error("the {what} {value:?} is not a name (1 to {MAX_NAME} letters, digits, '-', '_', '.' or spaces)")]
    BadName { what: &'static str, value: String },
    #[error("keyframes must be ascending and distinct: {previous} is followed by {next}")]
    KeyframeOrder { previous: u64, next: u64 },
    #[error("{count} keyframes; at most {MAX_KEYFRAMES} are accepted")]
    TooManyKeyframes { count: usize },
    #[error("{count} history entries; at most {MAX_HISTORY} are accepted")]
    TooLong { count: usize },
    #[error("the time {0:?} is not an RFC 3339 UTC time like 2026-12-14T09:30:00Z")]
    BadTime(String),
    #[error("the change {0:?} is not one line of at most 200 characters")]
    BadChange(String),
}

fn check_name(what: &'static str, value: &str) -> Result<(), LabelsError> {
    let ok = !value.trim().is_empty()
        && value.chars().count() <= MAX_NAME
        && value
            .chars()
            .all(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | '.' | ' '));
    if ok {
        Ok(())
    } else {
        Err(LabelsError::BadName {
            what,
            value: value.to_owned(),
        })
    }
}

impl Labels {
    /// Fresh labels, pending, recording who made them.
    pub fn new(task: Option<String>, keyframes: Vec<u64>, by: &str, at: &str) -> Result<Self, LabelsError> {
        let mut labels = Self {
            format: LABELS_FORMAT.to_owned(),
            version: LABELS_VERSION,
            task,
            keyframes,
            verdict: Verdict::Pending,
            history: Vec::new(),
        };
        labels.keyframes.sort_unstable();
        labels.keyframes.dedup();
        labels.record(by, at, "created")?;
        Ok(labels)
    }

    /// Parse and check a labels file's bytes.
    pub fn from_json(bytes: &[u8]) -> Result<Self, LabelsError> {
        // The format and version first, so that a newer file says so instead of failing on a
        // field this build does not know.
        #[derive(Deserialize)]
        struct Header {
            format: String,
            version: u32,
        }
        let header: Header = serde_json::from_slice(bytes).map_err(|e| LabelsError::Json(e.to_string()))?;
        if header.format != LABELS_FORMAT || header.version > LABELS_VERSION || header.version == 0 {
            return Err(LabelsError::Format {
                found: header.format,
                version: header.version,
            });
        }
        let labels: Self = serde_json::from_slice(bytes).map_err(|e| LabelsError::Json(e.to_string()))?;
        labels.validate()?;
        Ok(labels)
    }

    pub fn to_json(&self) -> Result<Vec<u8>, LabelsError> {
        self.validate()?;
        let mut bytes = serde_json::to_vec_pretty(self).map_err(|e| LabelsError::Json(e.to_string()))?;
        bytes.push(b'\n');
        Ok(bytes)
    }

    /// Every rule a labels file must keep.
    pub fn validate(&self) -> Result<(), LabelsError> {
        if let Some(task) = &self.task {
            check_name("task name", task)?;
        }
        if self.keyframes.len() > MAX_KEYFRAMES {
            return Err(LabelsError::TooManyKeyframes {
                count: self.keyframes.len(),
            });
        }
        if let Some(w) = self.keyframes.windows(2).find(|w| w[0] >= w[1]) {
            return Err(LabelsError::KeyframeOrder {
                previous: w[0],
                next: w[1],
            });
        }
        if self.history.len() > MAX_HISTORY {
            return Err(LabelsError::TooLong {
                count: self.history.len(),
            });
        }
        for change in &self.history {
            check_name("author", &change.by)?;
            parse_utc(&change.at)?;
            if change.what.chars().count() > 200 || change.what.contains('\n') {
                return Err(LabelsError::BadChange(change.what.clone()));
            }
        }
        Ok(())
    }

    /// Note a change at the end of the history.
    pub fn record(&mut self, by: &str, at: &str, what: &str) -> Result<(), LabelsError> {
        let change = LabelChange {
            by: by.to_owned(),
            at: at.to_owned(),
            what: what.to_owned(),
        };
        self.history.push(change);
        let checked = self.validate();
        if checked.is_err() {
            self.history.pop();
        }
        checked
    }

    /// Who changed the labels last, and when.
    pub fn last_change(&self) -> Option<&LabelChange> {
        self.history.last()
    }
}

/// `2026-12-14T09:30:00Z` for a time in seconds since the Unix epoch.
pub fn format_utc(unix_seconds: u64) -> String {
    let days = (unix_seconds / 86_400) as i64;
    let rem = unix_seconds % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Seconds since the Unix epoch of an RFC 3339 UTC time as [`format_utc`] writes it.
pub fn parse_utc(text: &str) -> Result<u64, LabelsError> {
    let bad = || LabelsError::BadTime(text.to_owned());
    let b = text.as_bytes();
    if b.len() != 20
        || b[4] != b'-'
        || b[7] != b'-'
        || b[10] != b'T'
        || b[13] != b':'
        || b[16] != b':'
        || b[19] != b'Z'
    {
        return Err(bad());
    }
    let num = |range: std::ops::Range<usize>| -> Result<u64, LabelsError> {
        let s = text.get(range).ok_or_else(bad)?;
        if !s.bytes().all(|c| c.is_ascii_digit()) {
            return Err(bad());
        }
        s.parse().map_err(|_| bad())
    };
    let (y, m, d) = (num(0..4)?, num(5..7)?, num(8..10)?);
    let (hh, mm, ss) = (num(11..13)?, num(14..16)?, num(17..19)?);
    if !(1970..=9999).contains(&y)
        || !(1..=12).contains(&m)
        || d == 0
        || d > days_in_month(y, m)
        || hh > 23
        || mm > 59
        || ss > 60
    {
        return Err(bad());
    }
    let days = days_from_civil(y as i64, m as u32, d as u32);
    Ok(days as u64 * 86_400 + hh * 3600 + mm * 60 + ss)
}

fn days_in_month(y: u64, m: u64) -> u64 {
    match m {
        2 if (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

// Howard Hinnant's civil-calendar algorithms (public domain, "chrono-Compatible Low-Level Date
// Algorithms"), for days since 1970-01-01.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = i64::from((m + 9) % 12);
    let doy = (153 * mp + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels() -> Labels {
        Labels::new(
            Some("bottle-to-sink".into()),
            vec![30, 10, 20, 20],
            "alice",
            "2026-12-14T09:30:00Z",
        )
        .unwrap()
    }

    #[test]
    fn labels_round_trip_and_keep_their_history() {
        let mut l = labels();
        assert_eq!(l.keyframes, [10, 20, 30], "sorted, duplicates dropped");
        l.verdict = Verdict::Accepted;
        l.record("bob", "2026-12-14T10:00:00Z", "accepted").unwrap();
        let back = Labels::from_json(&l.to_json().unwrap()).unwrap();
        assert_eq!(back, l);
        assert_eq!(back.last_change().unwrap().by, "bob");
    }

    #[test]
    fn malformed_labels_say_what_is_wrong() {
        let good = String::from_utf8(labels().to_json().unwrap()).unwrap();
        let cases = [
            ("", "not a labels file"),
            ("{\"format\": \"saner-demo-labels\"", "not a labels file"),
            (&good.replace("\"version\": 1", "\"version\": 7"), "version 7"),
            (&good.replace("saner-demo-labels", "other"), "format \"other\""),
            (&good.replace("bottle-to-sink", "a/b"), "task name \"a/b\""),
            (&good.replace("10,", "25,"), "25 is followed by 20"),
            (
                &good.replace("2026-12-14T09:30:00Z", "yesterday"),
                "\"yesterday\"",
            ),
            (&good.replace("\"pending\"", "\"maybe\""), "not a labels file"),
            (&good.replace("\"task\"", "\"tsak\""), "not a labels file"),
        ];
        for (text, expected) in cases {
            let err = Labels::from_json(text.as_bytes()).unwrap_err().to_string();
            assert!(err.contains(expected), "{text:?}: {err}");
        }
        let many: Vec<u64> = (0..=MAX_KEYFRAMES as u64).collect();
        let err = Labels::new(None, many, "alice", "2026-12-14T09:30:00Z").unwrap_err();
        assert!(matches!(err, LabelsError::TooManyKeyframes { .. }), "{err}");
    }

    #[test]
    fn utc_times_format_and_parse_back() {
        for t in [0, 951_782_400, 1_765_704_600, 4_102_444_799] {
            assert_eq!(parse_utc(&format_utc(t)).unwrap(), t);
        }
        assert_eq!(format_utc(951_782_400), "2000-02-29T00:00:00Z");
        for bad in [
            "2026-02-30T00:00:00Z",
            "2026-13-01T00:00:00Z",
            "2026-12-14 09:30:00Z",
            "2026-12-14T09:30:00+01",
        ] {
            assert!(parse_utc(bad).is_err(), "{bad}");
        }
    }
}
