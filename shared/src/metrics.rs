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

/// Table 3's header: the task, `single` (the R_i column), then R_final, ΔR, ZSFT, -F, -I for
/// each method.
fn table_header(single: &str, methods: &[(String, SequentialScores)]) -> String {
    let mut out = format!("| task | {single} |");
    for (name, _) in methods {
        for m in ["R_final", "ΔR", "ZSFT", "-F", "-I"] {
            out.push_str(&format!(" {name} {m} |"));
        }
    }
    out.push_str("\n| --- | --- |");
    out.push_str(&" --- |".repeat(5 * methods.len()));
    out.push('\n');
    out
}

/// The paper's Table 3 as Markdown: one row per task and an average row; `R_i` once, then
/// R_final, ΔR, ZSFT, -F, -I for each method.
pub fn markdown_table(tasks: &[String], methods: &[(String, SequentialScores)]) -> String {
    let all: Vec<Vec<TaskMetrics>> = methods.iter().map(|(_, s)| s.metrics()).collect();
    let mut out = table_header("R_i (single task)", methods);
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

/// The paper's Table 3 (real robot, 3 out-of-distribution trials per task), per task in the
/// paper's order (bottle to sink, bottle from sink, open oven, close oven), then the average
/// row as printed. `None` where the paper prints "---".
pub mod paper {
    use super::TaskMetrics;

    const fn row(single: f64, r: f64, d: f64, z: Option<f64>, f: f64, i: f64) -> TaskMetrics {
        TaskMetrics {
            single: Some(single),
            r_final: Some(r),
            delta_r: Some(d),
            zsft: z,
            recall: Some(f),
            plasticity: Some(i),
        }
    }

    pub const CLEAR: [TaskMetrics; 5] = [
        row(1.0, 0.067, 0.87, None, -0.80, -0.13),
        row(0.47, 0.13, 0.067, Some(0.20), -0.13, -0.33),
        row(0.87, 0.33, 0.20, Some(0.0), 0.13, -0.60),
        row(1.0, 0.87, 0.73, Some(0.13), 0.0, 0.13),
        row(0.84, 0.35, 0.47, Some(0.11), -0.20, -0.30),
    ];

    pub const SANER: [TaskMetrics; 5] = [
        row(1.0, 0.33, 0.33, None, 0.0, -0.67),
        row(0.47, 0.13, -0.067, Some(0.13), 0.067, -0.40),
        row(0.87, 0.33, 0.33, Some(0.0), 0.0, -0.53),
        row(1.0, 0.87, 0.20, Some(0.67), 0.0, -0.13),
        row(0.84, 0.42, 0.20, Some(0.26), 0.017, -0.44),
    ];

    /// The paper's rows for a method by its name, if it reports that method.
    pub fn rows(method: &str) -> Option<&'static [TaskMetrics; 5]> {
        match method.to_ascii_uppercase().as_str() {
            "CLEAR" => Some(&CLEAR),
            "SANER" => Some(&SANER),
            _ => None,
        }
    }
}

/// Table 3 with the methods side by side, as the paper prints it, and the paper's real-robot
/// value beside every cell, "ours (paper)" (only the value for a method the paper does not
/// report): rows per task and the average, columns R_i, then R_final, ΔR, ZSFT, -F, -I per
/// method.
pub fn comparison_table(tasks: &[String], methods: &[(String, SequentialScores)]) -> String {
    let fields = |m: &TaskMetrics| [m.r_final, m.delta_r, m.zsft, m.recall, m.plasticity];
    let both = |ours: Option<f64>, theirs: Option<Option<f64>>| match theirs {
        Some(t) => format!("{} ({})", cell(ours), cell(t)),
        None => cell(ours),
    };
    let all: Vec<(Vec<TaskMetrics>, Option<&[TaskMetrics; 5]>)> = methods
        .iter()
        .map(|(name, s)| (s.metrics(), paper::rows(name)))
        .collect();
    let any_paper = all.iter().find_map(|(_, p)| *p);
    let mut out = table_header("R_i", methods);
    let row = |label: &str, i: Option<usize>| {
        let pick = |metrics: &Vec<TaskMetrics>| match i {
            Some(i) => metrics.get(i).copied().unwrap_or_default(),
            None => average(metrics),
        };
        let theirs = |p: &[TaskMetrics; 5]| match i {
            Some(i) if i < 4 => Some(p[i]),
            Some(_) => None,
            None => Some(p[4]),
        };
        let single = all.iter().find_map(|(m, _)| pick(m).single);
        let paper_single = any_paper.and_then(theirs).map(|t| t.single);
        let mut line = format!("| {label} | {} |", both(single, paper_single));
        for (metrics, paper) in &all {
            let ours = fields(&pick(metrics));
            let reported = paper.and_then(theirs).map(|t| fields(&t));
            for (k, v) in ours.iter().enumerate() {
                line.push_str(&format!(" {} |", both(*v, reported.map(|r| r[k]))));
            }
        }
        line.push('\n');
        line
    };
    for (i, task) in tasks.iter().enumerate() {
        out.push_str(&row(task, Some(i)));
    }
    out.push_str(&row("**Average**", None));
    out
}

/// Mean and standard deviation (population) of the values present; `None` without any.
pub fn mean_and_spread(values: &[Option<f64>]) -> Option<(f64, f64)> {
    let v: Vec<f64> = values
        .iter()
        .flatten()
        .copied()
        .filter(|x| x.is_finite())
        .collect();
    if v.is_empty() {
        return None;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
    Some((mean, var.sqrt()))
}

/// The averages of several seeds' runs of the same methods: per method and metric, the mean
/// over seeds ± their standard deviation, and every seed's value.
pub fn seeds_table(runs: &[Vec<(String, SequentialScores)>]) -> String {
    let mut names: Vec<&str> = Vec::new();
    for run in runs {
        for (name, _) in run {
            if !names.contains(&name.as_str()) {
                names.push(name);
            }
        }
    }
    let mut out = format!(
        "Averages over the tasks, mean ± standard deviation over {} seed(s) (each seed's own value in brackets, in seed order)\n\n| method | R_final | ΔR | ZSFT | -F | -I |\n| --- | --- | --- | --- | --- | --- |\n",
        runs.len()
    );
    for name in names {
        let per_seed: Vec<TaskMetrics> = runs
            .iter()
            .filter_map(|run| run.iter().find(|(n, _)| n == name))
            .map(|(_, s)| average(&s.metrics()))
            .collect();
        let column = |f: fn(&TaskMetrics) -> Option<f64>| {
            let values: Vec<Option<f64>> = per_seed.iter().map(f).collect();
            let each = values.iter().map(|v| cell(*v)).collect::<Vec<_>>().join(", ");
            match mean_and_spread(&values) {
                Some((m, s)) => format!("{} ± {} ({each})", cell(Some(m)), cell(Some(s))),
                None => "---".to_owned(),
            }
        };
        out.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} |\n",
            column(|m| m.r_final),
            column(|m| m.delta_r),
            column(|m| m.zsft),
            column(|m| m.recall),
            column(|m| m.plasticity)
        ));
    }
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

#[cfg(test)]
mod comparison_tests {
    use super::*;

    /// The paper's own R values (Table 3's R_i and the R_{i,j} its SANER column implies) give
    /// back its SANER row beside itself, and several seeds average with their spread.
    #[test]
    fn the_comparison_puts_the_papers_value_beside_each_cell() {
        let tasks: Vec<String> = ["bottle-to-sink", "bottle-from-sink", "open-oven", "close-oven"]
            .map(String::from)
            .to_vec();
        let scores = SequentialScores {
            single: vec![Some(1.0), Some(0.47), Some(0.87), Some(1.0)],
            untrained: vec![],
            before: vec![Some(0.0), Some(0.13), Some(0.0), Some(0.67)],
            after: vec![Some(0.33), Some(0.067), Some(0.33), Some(0.87)],
            last: vec![Some(0.33), Some(0.13), Some(0.33), Some(0.87)],
        };
        let table = comparison_table(&tasks, &[("SANER".to_owned(), scores.clone())]);
        assert!(table.contains("| bottle-to-sink | 1.00 (1.00) | 0.33 (0.33) | 0.33 (0.33) | --- (---) | 0.00 (0.00) | -0.67 (-0.67) |"), "{table}");
        assert!(
            table.contains("| bottle-from-sink | 0.47 (0.47) | 0.13 (0.13) | -0.06 (-0.07) |"),
            "{table}"
        );
        assert!(
            table.contains("| **Average** | 0.83 (0.84) | 0.42 (0.42) |"),
            "{table}"
        );
        let both = comparison_table(
            &tasks,
            &[
                ("CLEAR".to_owned(), scores.clone()),
                ("EWC".to_owned(), scores.clone()),
            ],
        );
        let header = both.lines().next().unwrap_or_default();
        assert!(
            header.contains("CLEAR R_final") && header.contains("EWC -I"),
            "{header}"
        );
        assert!(
            both.contains("| 0.33 (0.07) |"),
            "CLEAR's paper value beside ours: {both}"
        );
        assert!(
            both.lines()
                .nth(2)
                .is_some_and(|l| l.ends_with("| 0.33 | 0.33 | --- | 0.00 | -0.67 |")),
            "the paper reports no EWC run: {both}"
        );

        let mut other = scores.clone();
        other.last = vec![Some(0.0); 4];
        let seeds = seeds_table(&[
            vec![("SANER".to_owned(), scores)],
            vec![("SANER".to_owned(), other)],
        ]);
        // R_final averages 0.415 (printed 0.42) and 0.0: mean 0.21, spread 0.21.
        assert!(seeds.contains("| SANER | 0.21 ± 0.21 (0.42, 0.00) |"), "{seeds}");
    }
}
