//! The paper's continual-learning metrics (section 4.1), from the scores of a sequential run.
//!
//! `R_{x,y}` is the mean score on task x after training on task y (y = ∅: before any
//! training); `R_x` is the score of a model trained on x alone. The schedule evaluates, at each
//! task switch, the task just trained and the next one, and every task at the end:
//!
//! - `R_final,i = R_{i,N}`
//! - `ΔR_i = R_{i,i} - R_{i,i-1}`, with `R_{0,-1} = R_{0,∅}`
//! - `ZSFT_i = R_{i,i-1} - R_{i,∅}`, undefined for the first task
//! - `F_i = R_{i,i} - R_{i,N}`, reported as `-F` (recall)
//! - `I_i = R_i - R_{i,i}`, reported as `-I` (plasticity)
//!
//! Like the paper, a missing `R_{i,∅}` is taken as 0 (a random policy scores about nothing on
//! these tasks).

/// One method's scores on tasks `0..N`, in training order. `None` where not measured.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequentialScores {
    /// `R_i`: each task trained alone.
    pub single: Vec<Option<f64>>,
    /// `R_{i,∅}`: before any training.
    pub untrained: Vec<Option<f64>>,
    /// `R_{i,i-1}`: just before training on task i (the first task's is `R_{0,∅}`).
    pub before: Vec<Option<f64>>,
    /// `R_{i,i}`: just after training on task i.
    pub after: Vec<Option<f64>>,
    /// `R_{i,N}`: after the last task.
    pub last: Vec<Option<f64>>,
}

/// The five metrics for one task, each `None` when its inputs were not measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TaskMetrics {
    pub single: Option<f64>,
    pub r_final: Option<f64>,
    pub delta_r: Option<f64>,
    pub zsft: Option<f64>,
    /// `-F`.
    pub recall: Option<f64>,
    /// `-I`.
    pub plasticity: Option<f64>,
}

fn at(values: &[Option<f64>], i: usize) -> Option<f64> {
    values.get(i).copied().flatten().filter(|v| v.is_finite())
}

impl SequentialScores {
    pub fn tasks(&self) -> usize {
        [
            self.single.len(),
            self.untrained.len(),
            self.before.len(),
            self.after.len(),
            self.last.len(),
        ]
        .into_iter()
        .max()
        .unwrap_or(0)
    }

    /// Each task's metrics, in order.
    pub fn metrics(&self) -> Vec<TaskMetrics> {
        (0..self.tasks())
            .map(|i| {
                let untrained = at(&self.untrained, i).unwrap_or(0.0);
                let before = if i == 0 {
                    at(&self.before, 0).or(Some(untrained))
                } else {
                    at(&self.before, i)
                };
                let after = at(&self.after, i);
                let last = at(&self.last, i);
                let single = at(&self.single, i);
                TaskMetrics {
                    single,
                    r_final: last,
                    delta_r: after.zip(before).map(|(a, b)| a - b),
                    zsft: if i == 0 {
                        None
                    } else {
                        before.map(|b| b - untrained)
                    },
                    recall: last.zip(after).map(|(l, a)| l - a),
                    plasticity: after.zip(single).map(|(a, s)| a - s),
                }
            })
            .collect()
    }
}

/// The mean over tasks where a metric is defined (the paper averages ZSFT over the tasks
/// after the first).
pub fn average(metrics: &[TaskMetrics]) -> TaskMetrics {
    let mean = |f: fn(&TaskMetrics) -> Option<f64>| {
        let v: Vec<f64> = metrics.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    TaskMetrics {
        single: mean(|m| m.single),
        r_final: mean(|m| m.r_final),
        delta_r: mean(|m| m.delta_r),
        zsft: mean(|m| m.zsft),
        recall: mean(|m| m.recall),
        plasticity: mean(|m| m.plasticity),
    }
}

fn cell(v: Option<f64>) -> String {
    match v {
        // Rounded values print as "-0.00" otherwise.
        Some(v) if v.abs() < 0.005 => "0.00".to_owned(),
        Some(v) => format!("{v:.2}"),
        None => "---".to_owned(),
    }
}

/// The paper's Table 3 as Markdown: one row per task and an average row; `R_i` once, then
/// R_final, ΔR, ZSFT, -F, -I for each method.
pub fn markdown_table(tasks: &[String], methods: &[(String, SequentialScores)]) -> String {
    let all: Vec<Vec<TaskMetrics>> = methods.iter().map(|(_, s)| s.metrics()).collect();
    let mut out = String::new();
    out.push_str("| task | R_i (single task) |");
    for (name, _) in methods {
        for m in ["R_final", "ΔR", "ZSFT", "-F", "-I"] {
            out.push_str(&format!(" {name} {m} |"));
        }
    }
    out.push_str("\n| --- | --- |");
    out.push_str(&" --- |".repeat(5 * methods.len()));
    out.push('\n');
    let row = |label: &str, per_method: Vec<TaskMetrics>| {
        let single = per_method.iter().find_map(|m| m.single);
        let mut line = format!("| {label} | {} |", cell(single));
        for m in &per_method {
            for v in [m.r_final, m.delta_r, m.zsft, m.recall, m.plasticity] {
                line.push_str(&format!(" {} |", cell(v)));
            }
        }
        line.push('\n');
        line
    };
    for (i, task) in tasks.iter().enumerate() {
        out.push_str(&row(
            task,
            all.iter()
                .map(|m| m.get(i).copied().unwrap_or_default())
                .collect(),
        ));
    }
    out.push_str(&row("**Average**", all.iter().map(|m| average(m)).collect()));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn some(v: &[f64]) -> Vec<Option<f64>> {
        v.iter().map(|&x| Some(x)).collect()
    }

    /// The paper's SANER column of Table 3, from R values in fifteenths (three trials of
    /// scores in steps of 0.2 average to multiples of 1/15).
    #[test]
    fn the_papers_saner_column_follows_from_its_r_values() {
        let f = |n: f64| n / 15.0;
        let scores = SequentialScores {
            single: some(&[f(15.0), f(7.0), f(13.0), f(15.0)]),
            untrained: vec![],
            before: vec![None, Some(f(2.0)), Some(0.0), Some(f(10.0))],
            after: some(&[f(5.0), f(1.0), f(5.0), f(13.0)]),
            last: some(&[f(5.0), f(2.0), f(5.0), f(13.0)]),
        };
        let m = scores.metrics();
        let close = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 0.006);
        // Bottle to sink: 0.33, 0.33, ---, 0, -0.67.
        assert!(close(m[0].r_final, 0.33) && close(m[0].delta_r, 0.33));
        assert_eq!(m[0].zsft, None);
        assert!(close(m[0].recall, 0.0) && close(m[0].plasticity, -0.67));
        // Bottle from sink: 0.13, -0.067, 0.13, 0.067, -0.40.
        assert!(close(m[1].r_final, 0.13) && close(m[1].delta_r, -0.067));
        assert!(close(m[1].zsft, 0.13) && close(m[1].recall, 0.067) && close(m[1].plasticity, -0.40));
        // Open oven: 0.33, 0.33, 0.0, 0.0, -0.53; close oven: 0.87, 0.20, 0.67, 0.0, -0.13.
        assert!(close(m[2].delta_r, 0.33) && close(m[2].zsft, 0.0) && close(m[2].plasticity, -0.53));
        assert!(close(m[3].r_final, 0.87) && close(m[3].delta_r, 0.20) && close(m[3].zsft, 0.67));
        assert!(close(m[3].recall, 0.0) && close(m[3].plasticity, -0.13));
        // Averages: 0.42, 0.20, 0.26 (over three tasks), 0.017, and -0.43 (the paper prints
        // -0.44 from its rounded cells, and R_i 0.84 where the fifteenths give 0.833).
        let avg = average(&m);
        assert!(close(avg.r_final, 0.4167) && close(avg.delta_r, 0.2) && close(avg.zsft, 0.2667));
        assert!(close(avg.recall, 0.0167) && close(avg.plasticity, -0.4333));
        let table = markdown_table(
            &["bottle-to-sink".into(), "b".into(), "c".into(), "d".into()],
            &[("SANER".into(), scores)],
        );
        assert!(
            table.contains("| bottle-to-sink | 1.00 | 0.33 | 0.33 | --- | 0.00 | -0.67 |"),
            "{table}"
        );
        assert!(
            table.contains("| **Average** | 0.83 | 0.42 | 0.20 | 0.27 | 0.02 | -0.43 |"),
            "{table}"
        );
    }

    #[test]
    fn signs_follow_the_paper_and_missing_values_stay_missing() {
        // Forgetting shows as negative recall, learning less than alone as negative plasticity.
        let scores = SequentialScores {
            single: vec![Some(1.0), None],
            untrained: vec![Some(0.2), Some(0.4)],
            before: vec![None, Some(0.6)],
            after: vec![Some(0.8), Some(0.9)],
            last: vec![Some(0.2), None],
        };
        let m = scores.metrics();
        assert_eq!(m[0].delta_r, Some(0.8 - 0.2), "first task: ΔR from R_∅");
        assert_eq!(m[0].recall, Some(0.2 - 0.8));
        assert!((m[0].plasticity.unwrap() - (0.8 - 1.0)).abs() < 1e-12);
        assert!(
            (m[1].zsft.unwrap() - 0.2).abs() < 1e-12,
            "ZSFT subtracts R_∅ when measured"
        );
        assert_eq!((m[1].recall, m[1].plasticity, m[1].r_final), (None, None, None));
        let nan = SequentialScores {
            after: vec![Some(f64::NAN)],
            ..SequentialScores::default()
        };
        assert_eq!(nan.metrics()[0].delta_r, None);
        assert_eq!(average(&[]).r_final, None);
    }
}
