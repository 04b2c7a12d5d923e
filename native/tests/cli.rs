//! The `saner` binary as a user runs it.

use std::process::{Command, Output};

fn saner(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("the saner binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A path of this test's own under the system's temporary folder, with whatever an earlier,
/// interrupted run left there removed (the test creates what it needs in it).
fn fresh_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("saner-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The number right after `label` in `text`.
fn number_after(text: &str, label: &str) -> usize {
    let rest = &text[text
        .find(label)
        .unwrap_or_else(|| panic!("{label:?} not in:\n{text}"))
        + label.len()..];
    let digits: String = rest
        .trim_start()
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits
        .parse()
        .unwrap_or_else(|_| panic!("no number after {label:?} in:\n{text}"))
}

#[test]
fn help_lists_the_subcommands() {
    let out = saner(&["--help"]);
    assert!(out.status.success());
    let text = stdout(&out);
    assert!(text.contains("cloud"), "{text}");
    assert!(text.contains("Stretch"), "{text}");
    let out = saner(&["cloud", "--help"]);
    assert!(stdout(&out).contains("--max-depth"));
}

#[test]
fn cloud_reports_every_stage_of_the_synthetic_kitchen() {
    let out = saner(&["cloud", "--seed", "3"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let text = stdout(&out);
    let context = number_after(&text, "): context ");
    let current = number_after(&text, "+ current ");
    let removed = number_after(&text, "MRP stream: ");
    let mrp = number_after(&text, "inside the end-effector prism, ");
    let lattice = number_after(&text, "action stream: ");
    let action = number_after(&text, "put first, ");
    assert!(context > 0 && current > context, "{text}");
    assert!(
        removed > 0,
        "the gripper is in view, so the prism removes points:\n{text}"
    );
    assert_eq!(mrp, number_after(&text, " = ") - removed);
    assert_eq!(number_after(&text, " = "), context + current);
    assert_eq!(lattice, 120);
    assert_eq!(action, mrp + lattice);
    assert!(text.contains("SA1") && text.contains("SA2"), "{text}");
    // Same seed, same report apart from the timings.
    let again = stdout(&saner(&["cloud", "--seed", "3"]));
    assert_eq!(strip_timings(&text), strip_timings(&again));
}

/// The report without its timings, which vary from run to run.
fn strip_timings(text: &str) -> String {
    text.lines()
        .map(|line| {
            let words: Vec<&str> = line.split_whitespace().collect();
            words
                .iter()
                .enumerate()
                .filter(|(i, w)| {
                    !w.starts_with("ms") && !words.get(i + 1).is_some_and(|n| n.starts_with("ms"))
                })
                .map(|(_, w)| *w)
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn bad_settings_and_empty_crops_are_clear_errors() {
    let out = saner(&["cloud", "--max-depth", "0"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("--max-depth must be a positive"),
        "{}",
        stderr(&out)
    );

    let out = saner(&["cloud", "--max-depth", "0.05"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("context frame") && err.contains("empty after the depth crop"),
        "{err}"
    );
}

#[test]
fn act_runs_a_policy_and_its_checkpoint_round_trips() {
    let dir = std::env::temp_dir().join(format!("saner-cli-act-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temporary folder");
    let path = dir.join("policy.bpk");
    let path_arg = path.to_str().expect("utf-8 path");

    let out = saner(&["act", "--seed", "5", "--save-policy", path_arg]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let first = stdout(&out);
    let action_line = first
        .lines()
        .find(|l| l.starts_with("action:"))
        .expect("an action line");
    let numbers: Vec<f32> = action_line
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter_map(|w| w.parse().ok())
        .collect();
    assert_eq!(numbers.len(), 9, "{action_line}");
    let q_norm: f32 = numbers[3..7].iter().map(|v| v * v).sum();
    assert!((q_norm - 1.0).abs() < 0.01, "{action_line}");
    assert!(first.contains("MRP stream attention over") && first.contains("action stream attention over"));

    // A different seed initialises a different policy, but loading the saved one restores
    // the same action.
    let loaded = stdout(&saner(&["act", "--seed", "5", "--policy", path_arg]));
    let other = stdout(&saner(&["act", "--seed", "6"]));
    let action = |text: &str| text.lines().find(|l| l.starts_with("action:")).map(str::to_owned);
    assert_eq!(action(&loaded), action(&first));
    assert_ne!(action(&other), action(&first));

    let out = saner(&["act", "--variant", "no-mrp", "--policy", path_arg]);
    assert!(!out.status.success(), "a policy of another shape must be refused");
    assert!(stderr(&out).contains("policy.bpk"), "{}", stderr(&out));
    let out = saner(&["act", "--policy", dir.join("absent.bpk").to_str().expect("utf-8")]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("cannot read"), "{}", stderr(&out));
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// A fresh folder `name` with two synthetic demonstrations in `demos/` (written by `saner
/// demos synth`): the folder, the demonstrations' path and the training run's folder.
fn two_synthetic_demos(name: &str) -> (std::path::PathBuf, String, std::path::PathBuf) {
    let dir = fresh_dir(name);
    let demos = dir.join("demos").to_str().expect("utf-8").to_owned();
    let out = saner(&["demos", "synth", &demos, "--count", "2"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let run = dir.join("run");
    (dir, demos, run)
}

/// `saner train-policy` on `demos` into `out` for `steps` in all, with `extra`; coarse voxels
/// keep each step to a fraction of a second on a CPU.
fn train_policy(demos: &str, out: &str, steps: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "train-policy",
        "--demos",
        demos,
        "--out",
        out,
        "--steps",
        steps,
        "--current-voxel",
        "0.05",
        "--context-voxel",
        "0.08",
        "--device",
        "flex",
    ];
    args.extend_from_slice(extra);
    saner(&args)
}

/// `saner demos synth` writes demonstrations, `saner train` learns from them with
/// checkpoints, `--resume` continues where it stopped, and `saner act` runs the result.
#[test]
fn train_checkpoints_resumes_and_hands_its_policy_to_act() {
    let (dir, demos_arg, out_dir) = two_synthetic_demos("train");
    let (demos_arg, out_arg) = (demos_arg.as_str(), out_dir.to_str().expect("utf-8"));
    let listed = stdout(&saner(&["demos", "list", demos_arg]));
    assert!(
        listed.contains("2 demonstrations") && listed.contains("3 keyframes"),
        "{listed}"
    );

    let train = |steps: &str, extra: &[&str]| {
        let every = ["--checkpoint-every", "2"];
        train_policy(demos_arg, out_arg, steps, &[&every[..], extra].concat())
    };
    let out = train("3", &["--target-shift", "0.9"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("--target-shift must be"),
        "{}",
        stderr(&out)
    );
    let out = train(
        "3",
        &[
            "--mrp-locality-ramp",
            "4",
            "--target-shift",
            "0.04",
            "--colour-jitter",
            "0.6",
            "--gripper-shift",
            "0.02",
        ],
    );
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("trained 3 steps"), "{text}");
    assert!(
        text.contains("position error over the 4 demonstrated transitions (4 samplings each)"),
        "{text}"
    );
    assert!(text.contains("(bias)") && text.contains("(spread)"), "{text}");
    let files = |d: &std::path::Path| {
        let mut names: Vec<String> = std::fs::read_dir(d)
            .expect("the run folder")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    };
    // Only the newest generation is kept.
    assert_eq!(
        files(&out_dir),
        [
            "losses.csv",
            "optimiser-00000003.bpk",
            "policy-00000003.bpk",
            "training.json"
        ]
    );

    let out = train("3", &[]);
    assert!(!out.status.success(), "a second run must not overwrite the first");
    assert!(stderr(&out).contains("--resume"), "{}", stderr(&out));

    let out = train("5", &["--resume"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    assert!(stdout(&out).contains("trained 2 steps"), "{}", stdout(&out));
    assert!(stdout(&out).contains("now at step 5"), "{}", stdout(&out));
    // The locality's ramp is the run's, not the command line's: the resumed run, which did
    // not name it, kept the one it began with.
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("training.json")).expect("the training state"))
            .expect("JSON");
    assert_eq!(
        state["mrp_locality_ramp"],
        serde_json::json!({"start": 100.0, "steps": 4}),
        "{state}"
    );
    let shift = &state["target_shift"];
    assert!(
        (shift["radius"].as_f64().unwrap_or(0.0) - 0.15).abs() < 1e-6
            && (shift["half_range"][2].as_f64().unwrap_or(0.0) - 0.02).abs() < 1e-6,
        "{state}"
    );
    let jitter = &state["colour_jitter"];
    assert!(
        (jitter["gain"].as_f64().unwrap_or(0.0) - 0.6).abs() < 1e-6
            && (jitter["offset"].as_f64().unwrap_or(0.0) - 0.3).abs() < 1e-6,
        "{state}"
    );
    assert_eq!(
        state["gripper_shift"],
        serde_json::json!([0.02, 0.02, 0.02]),
        "{state}"
    );
    let losses = std::fs::read_to_string(out_dir.join("losses.csv")).expect("the loss log");
    assert_eq!(
        losses.lines().count(),
        1 + 5,
        "a header and one line per step:\n{losses}"
    );
    assert!(
        losses.lines().skip(1).all(|l| l.split(',').count() == 10),
        "{losses}"
    );

    let out = saner(&["act", "--policy", out_arg, "--device", "flex"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    assert!(stdout(&out).contains("loaded from"), "{}", stdout(&out));

    let other = dir.join("other");
    let out = saner(&[
        "train-policy",
        "--demos",
        dir.join("absent").to_str().expect("utf-8"),
        "--out",
        other.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("absent"), "{}", stderr(&out));
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// `saner train-policy --weight-average` keeps the averaged weights beside the trained ones in
/// every checkpoint, a resumed run goes on averaging them, and a training folder hands the
/// average to `saner act`.
#[test]
fn train_policy_keeps_a_weight_average_through_a_resume() {
    let (dir, demos_arg, out_dir) = two_synthetic_demos("train-average");
    let (demos_arg, out_arg) = (demos_arg.as_str(), out_dir.to_str().expect("utf-8"));
    let train = |steps: &str, extra: &[&str]| train_policy(demos_arg, out_arg, steps, extra);
    let out = train("3", &["--weight-average", "1"]);
    assert!(!out.status.success(), "a decay of 1 would never move the average");
    assert!(
        stderr(&out).contains("--weight-average must be"),
        "{}",
        stderr(&out)
    );
    let out = train("3", &["--weight-average", "0.9"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let state = |d: &std::path::Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join("training.json")).expect("the training state"))
            .expect("JSON")
    };
    let first = state(&out_dir);
    assert_eq!(first["average"], "average-00000003.bpk", "{first}");
    assert!(
        (first["weight_average"].as_f64().unwrap_or(0.0) - 0.9).abs() < 1e-6,
        "{first}"
    );
    let bytes = |name: &str| std::fs::read(out_dir.join(name)).expect("a checkpoint file");
    assert_ne!(
        bytes("average-00000003.bpk"),
        bytes("policy-00000003.bpk"),
        "the average lags the trained weights"
    );

    // Resumed without the flag, the run keeps its average and the previous generation's
    // files, the average's too, are gone.
    let out = train("5", &["--resume"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let resumed = state(&out_dir);
    assert_eq!(resumed["average"], "average-00000005.bpk", "{resumed}");
    let mut names: Vec<String> = std::fs::read_dir(&out_dir)
        .expect("the run folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "average-00000005.bpk",
            "losses.csv",
            "optimiser-00000005.bpk",
            "policy-00000005.bpk",
            "training.json"
        ]
    );
    let out = saner(&["act", "--policy", out_arg, "--device", "flex"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    assert!(stdout(&out).contains("average-00000005.bpk"), "{}", stdout(&out));
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// `--weight-average` is CLEAR's: asked of a run without CLEAR it is refused before anything
/// runs, not silently ignored.
#[test]
fn a_weight_average_without_clear_is_refused() {
    let dir = fresh_dir("average-without-clear");
    let out_arg = dir.to_str().expect("utf-8");
    for args in [
        &[
            "experiment",
            "sequential",
            "--method",
            "saner",
            "--weight-average",
            "0.99",
            "--out",
            out_arg,
        ][..],
        &["experiment", "ewc", "--weight-average", "0.99", "--out", out_arg][..],
    ] {
        let out = saner(args);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            stderr(&out).contains("--weight-average is CLEAR's"),
            "{}",
            stderr(&out)
        );
        assert!(!dir.exists(), "nothing was written");
    }
}

#[test]
fn sim_list_names_every_task_and_its_settings() {
    let out = saner(&["sim", "list"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let text = stdout(&out);
    for task in ["bottle-to-sink", "bottle-from-sink", "open-oven", "close-oven"] {
        assert!(text.contains(task), "{task} missing:\n{text}");
    }
    assert_eq!(text.matches("out of distribution").count(), 12, "{text}");
    assert!(text.contains("unseen red oven"), "{text}");
    assert!(
        text.contains("probe-painted") && text.matches("probe (diagnostic)").count() == 15,
        "every task's probes, apart from its scored settings:\n{text}"
    );
}

#[test]
fn sim_demos_write_folders_that_demos_list_reads_and_refuse_to_overwrite() {
    let dir = fresh_dir("sim-demos");
    let out_dir = dir.to_str().unwrap();
    let args = [
        "sim",
        "demos",
        "--out",
        out_dir,
        "--task",
        "open-oven",
        "--width",
        "160",
    ];
    let out = saner(&args);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let listed = saner(&["demos", "list", out_dir]);
    let text = stdout(&listed);
    assert!(
        text.contains("recording, task open-oven, 10 keyframes of 10 frames, accepted"),
        "{text}"
    );
    assert!(text.contains("2 demonstrations"), "{text}");

    let again = saner(&args);
    assert!(!again.status.success());
    assert!(stderr(&again).contains("--replace"), "{}", stderr(&again));
    let mut replace = args.to_vec();
    replace.push("--replace");
    let replaced = saner(&replace);
    assert!(replaced.status.success(), "stderr:\n{}", stderr(&replaced));
    let entries: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        entries.len(),
        2,
        "no leftovers beside the two demonstrations: {entries:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The expert recorded in the unseen settings is what `train-policy --holdout` measures a
/// policy's generalisation on: every few steps into `holdout.csv`, and at the end.
#[test]
fn unseen_settings_recorded_by_the_expert_measure_generalisation_during_training() {
    let dir = fresh_dir("holdout");
    let (demos, unseen, run) = (dir.join("demos"), dir.join("unseen"), dir.join("run"));
    let (demos, unseen, run) = (
        demos.to_str().unwrap(),
        unseen.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    let record = |out: &str, settings: &[&str]| {
        let mut args = vec![
            "sim",
            "demos",
            "--out",
            out,
            "--task",
            "bottle-to-sink",
            "--width",
            "160",
        ];
        for s in settings {
            args.extend_from_slice(&["--setting", s]);
        }
        saner(&args)
    };
    let out = record(demos, &[]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let out = record(unseen, &["unseen"]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let mut names: Vec<String> = std::fs::read_dir(unseen)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "bottle-to-sink-ood-1",
            "bottle-to-sink-ood-2",
            "bottle-to-sink-ood-3"
        ]
    );
    let wrong = record(dir.join("wrong").to_str().unwrap(), &["ood-9"]);
    assert!(!wrong.status.success());
    assert!(
        stderr(&wrong).contains("demo-0, demo-1, ood-1, ood-2, ood-3"),
        "{}",
        stderr(&wrong)
    );
    assert!(!dir.join("wrong").exists(), "a refused request writes nothing");

    let train = |holdout: &str, out: &str| {
        let extra = [
            "--holdout",
            holdout,
            "--holdout-every",
            "2",
            "--mrp-locality-cost",
            "1200",
            "--prism-pose",
            "each-frame",
        ];
        train_policy(demos, out, "3", &extra)
    };
    let negative = saner(&[
        "train-policy",
        "--demos",
        demos,
        "--offset-cost=-1",
        "--out",
        dir.join("negative").to_str().unwrap(),
    ]);
    assert!(!negative.status.success());
    assert!(
        stderr(&negative).contains("--offset-cost must be"),
        "{}",
        stderr(&negative)
    );
    let unknown_pose = saner(&[
        "train-policy",
        "--demos",
        demos,
        "--prism-pose",
        "own",
        "--out",
        dir.join("unknown-pose").to_str().unwrap(),
    ]);
    assert_eq!(unknown_pose.status.code(), Some(2), "{}", stderr(&unknown_pose));
    assert!(
        stderr(&unknown_pose).contains("current, each-frame"),
        "{}",
        stderr(&unknown_pose)
    );
    assert!(!dir.join("unknown-pose").exists());
    let same = train(demos, dir.join("same").to_str().unwrap());
    assert!(!same.status.success());
    assert!(
        stderr(&same).contains("the training folder itself"),
        "{}",
        stderr(&same)
    );

    let out = train(unseen, run);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("held out (never trained on): position error over 27 transitions"),
        "{text}"
    );
    let csv = std::fs::read_to_string(std::path::Path::new(run).join("holdout.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.iter().map(|r| r[0]).collect::<Vec<_>>(), ["2", "3"], "{csv}");
    for row in &rows {
        assert_eq!(row[1], "27", "{csv}");
        let error: f64 = row[2].parse().unwrap();
        let mrp_miss: f64 = row[6].parse().unwrap();
        assert!(
            error > 0.0 && error < 2.0 && mrp_miss > 0.0 && mrp_miss < 2.0,
            "{csv}"
        );
    }
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(std::path::Path::new(run).join("training.json")).unwrap())
            .unwrap();
    assert!(
        state["holdout_error"].as_f64().is_some_and(|e| e > 0.0),
        "{state}"
    );
    assert_eq!(state["loss_weights"]["mrp_locality"], 1200.0, "{state}");
    assert_eq!(state["loss_weights"]["offset"], 100.0, "{state}");
    assert_eq!(state["prism_pose"], "each-frame", "{state}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sim_eval_scores_the_expert_and_explains_a_wrong_setting() {
    let out = saner(&[
        "sim",
        "eval",
        "--policy",
        "expert",
        "--task",
        "close-oven",
        "--setting",
        "ood-3",
        "--trials",
        "1",
        "--width",
        "160",
    ]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    assert!(
        stdout(&out).contains("close-oven ood-3: 1.00 ± 0.00 over 1 trials"),
        "{}",
        stdout(&out)
    );
    let wrong = saner(&[
        "sim",
        "eval",
        "--policy",
        "expert",
        "--task",
        "open-oven",
        "--setting",
        "ood-9",
    ]);
    assert!(!wrong.status.success());
    let text = stderr(&wrong);
    assert!(text.contains("ood-9") && text.contains("demo-0"), "{text}");
}

#[test]
fn sim_names_a_missing_urdf_and_how_to_get_one() {
    let out = saner(&[
        "sim",
        "show",
        "--task",
        "open-oven",
        "--urdf",
        "/nonexistent/stretch.urdf",
    ]);
    assert!(!out.status.success());
    let text = stderr(&out);
    assert!(
        text.contains("/nonexistent/stretch.urdf") && text.contains("scripts/setup"),
        "{text}"
    );
}

/// `--record`'s episode: one recording that `demos list` counts and `demos show` reads as
/// a labelled recording, with the agent's topics at every step and the episode's score.
fn check_recorded_episode(recorded: &str, task_setting: &str, episode: &serde_json::Value, learned: bool) {
    let folders: Vec<_> = std::fs::read_dir(recorded)
        .expect("the recordings folder")
        .map(|e| e.expect("an entry").path())
        .collect();
    assert_eq!(
        folders.len(),
        1,
        "one episode, one recording, nothing half-written: {folders:?}"
    );
    let name = folders[0]
        .to_string_lossy()
        .rsplit('/')
        .next()
        .unwrap_or_default()
        .to_owned();
    assert!(name.starts_with(&format!("{task_setting}-trial0-")), "{name}");
    let listed = saner(&["demos", "list", recorded]);
    assert!(listed.status.success(), "{}", stderr(&listed));
    assert!(
        stdout(&listed).contains("1 demonstrations"),
        "{}",
        stdout(&listed)
    );
    let shown = saner(&["demos", "show", &folders[0].to_string_lossy()]);
    assert!(shown.status.success(), "{}", stderr(&shown));
    let text = stdout(&shown);
    let steps = episode["steps"].as_u64().expect("steps");
    let count = |topic: &str| {
        text.lines()
            .find(|l| l.trim_start().starts_with(&format!("{topic} [")))
            .and_then(|l| l.rsplit(": ").next())
            .and_then(|n| n.trim_end_matches(" messages").parse::<u64>().ok())
            .unwrap_or(0)
    };
    assert_eq!(count("/saner/action"), steps, "one action a step:\n{text}");
    // The expert's plan has no cloud or attention behind it.
    let drawn = if learned { steps } else { 0 };
    assert_eq!(count("/saner/cloud"), drawn, "{text}");
    assert_eq!(count("/saner/markers"), drawn);
    assert_eq!(count("/camera/color/image_raw"), steps, "a frame a step");
    // One status as the episode begins, one a step, one at its end.
    assert_eq!(count("/saner/status"), steps + 2);
    let task = task_setting.rsplit_once("-demo").map_or(task_setting, |(t, _)| t);
    assert!(text.contains(&format!("task: {task}")), "{text}");
    assert!(text.contains("verdict: pending"), "{text}");
    let score = episode["score"].as_f64().expect("a score");
    assert!(
        text.contains(&format!("recorded episode: score {score:.2}")),
        "{text}"
    );
}

#[test]
fn a_recorded_episode_is_labelled_and_trained_on_like_a_demonstration() {
    let dir = fresh_dir("recorded-episode");
    let (recorded, report) = (dir.join("episodes"), dir.join("report.json"));
    let (recorded, report) = (recorded.to_str().unwrap(), report.to_str().unwrap());
    let out = saner(&[
        "sim",
        "eval",
        "--policy",
        "expert",
        "--task",
        "open-oven",
        "--setting",
        "demo-0",
        "--trials",
        "1",
        "--width",
        "160",
        "--report",
        report,
        "--record",
        recorded,
    ]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let episodes: serde_json::Value = serde_json::from_slice(&std::fs::read(report).unwrap()).unwrap();
    check_recorded_episode(recorded, "open-oven-demo-0", &episodes[0], false);
    let steps = episodes[0]["steps"].as_u64().unwrap();
    assert!(
        steps >= 2,
        "the expert's episode has several frames: {}",
        episodes[0]
    );
    let folder = std::fs::read_dir(recorded)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let accepted = saner(&["demos", "label", folder.to_str().unwrap(), "--accept"]);
    assert!(accepted.status.success(), "{}", stderr(&accepted));
    let trained_dir = dir.join("trained");
    let trained = saner(&[
        "train-policy",
        "--demos",
        recorded,
        "--out",
        trained_dir.to_str().unwrap(),
        "--steps",
        "1",
        "--current-voxel",
        "0.05",
        "--context-voxel",
        "0.08",
        "--device",
        "ndarray",
    ]);
    assert!(trained.status.success(), "{}", stderr(&trained));
    // Every frame a keyframe: one transition between each two.
    let transitions = format!("over the {} demonstrated transitions", steps - 1);
    assert!(stdout(&trained).contains(&transitions), "{}", stdout(&trained));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_policy_trained_on_the_simulators_demonstrations_runs_scored_episodes() {
    let dir = fresh_dir("sim-train");
    let (demos, run, report) = (dir.join("demos"), dir.join("run"), dir.join("report.json"));
    let recorded = dir.join("episodes");
    let recorded = recorded.to_str().unwrap();
    let (demos, run, report) = (
        demos.to_str().unwrap(),
        run.to_str().unwrap(),
        report.to_str().unwrap(),
    );
    let small = ["--width", "160"];
    let out = saner(
        &[
            &["sim", "demos", "--out", demos, "--task", "bottle-to-sink"][..],
            &small,
        ]
        .concat(),
    );
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    // One training step on coarse clouds: the policy is poor, the path is what is checked.
    let out = saner(&[
        "train-policy",
        "--demos",
        demos,
        "--out",
        run,
        "--steps",
        "1",
        "--current-voxel",
        "0.05",
        "--context-voxel",
        "0.08",
        "--device",
        "ndarray",
    ]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let out = saner(
        &[
            &[
                "sim",
                "eval",
                "--policy",
                run,
                "--task",
                "bottle-to-sink",
                "--setting",
                "demo-0",
                "--trials",
                "1",
            ][..],
            &["--device", "ndarray", "--report", report, "--record", recorded],
            &small,
        ]
        .concat(),
    );
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let episodes: serde_json::Value = serde_json::from_slice(&std::fs::read(report).unwrap()).unwrap();
    check_recorded_episode(recorded, "bottle-to-sink-demo-0", &episodes[0], true);
    let episode = &episodes[0];
    assert_eq!(episode["task"], "bottle-to-sink");
    let score = episode["score"].as_f64().unwrap();
    assert!(
        saner_shared::rubric::TIERS
            .iter()
            .any(|&t| (f64::from(t) - score).abs() < 1e-6)
            || score == 0.0
    );
    let steps = episode["steps"].as_u64().unwrap();
    assert!((1..=21).contains(&steps), "{episode}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn users_are_added_listed_and_removed_and_a_corrupt_file_is_left_alone() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli-users");
    let _ = std::fs::remove_dir_all(&dir);
    let file = dir.join("users.json");
    let path = file.to_string_lossy().into_owned();
    let users = |args: &[&str]| {
        let mut all = vec!["users", "--users", path.as_str()];
        all.extend_from_slice(args);
        saner(&all)
    };
    // Without --password-stdin a password is generated and shown once.
    let out = users(&["add", "ada", "--role", "operator"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let password = text
        .lines()
        .find_map(|l| l.strip_prefix("password (shown once): "))
        .expect("the generated password");
    assert_eq!(password.len(), 32);
    assert!(
        !std::fs::read_to_string(&file)
            .expect("the file")
            .contains(password)
    );
    let again = users(&["add", "ada", "--role", "viewer"]);
    assert!(!again.status.success());
    assert!(stderr(&again).contains("--replace"), "{}", stderr(&again));
    let bad = users(&["add", "not a name", "--role", "viewer"]);
    assert!(!bad.status.success());
    let out = users(&["add", "bo", "--role", "labeler"]);
    assert!(out.status.success());
    let listed = stdout(&users(&["list"]));
    assert!(
        listed.contains("ada") && listed.contains("operator") && listed.contains("labeler"),
        "{listed}"
    );
    assert!(users(&["remove", "bo"]).status.success());
    assert!(!stdout(&users(&["list"])).contains("bo "));
    assert!(!users(&["remove", "bo"]).status.success());

    std::fs::write(&file, b"{ half a file").expect("write");
    let out = users(&["add", "cy", "--role", "viewer"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("nothing was changed"), "{}", stderr(&out));
    assert_eq!(std::fs::read(&file).expect("read"), b"{ half a file");

    // Serving beyond loopback without users is refused before anything starts.
    std::fs::remove_file(&file).expect("remove");
    let out = saner(&[
        "serve",
        "--http",
        "0.0.0.0:0",
        "--users",
        path.as_str(),
        "--cloud-test",
        "10",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("saner users add"), "{}", stderr(&out));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `saner bench` times each measure at each size and ends with one JSON line a script can
/// read: the device, the batch, and a median per measure and size.
#[test]
fn bench_times_the_learning_core_and_ends_with_json() {
    let out = saner(&[
        "bench",
        "--device",
        "flex",
        "--points",
        "300",
        "--points",
        "500",
        "--batch",
        "2",
        "--seconds",
        "0.01",
    ]);
    assert!(out.status.success(), "stderr:\n{}", stderr(&out));
    let text = stdout(&out);
    let last = text.lines().last().unwrap_or_default();
    let json: serde_json::Value = serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {last:?}"));
    assert_eq!(json["device"], "flex (CPU)");
    assert_eq!(json["batch"], 2);
    for measure in [
        "abip_train_ms",
        "abip_infer_ms",
        "saner_update_ms",
        "clear_update_ms",
    ] {
        for size in ["300", "500"] {
            let ms = json[measure][size]
                .as_f64()
                .unwrap_or_else(|| panic!("{measure} at {size}: {json}"));
            assert!(ms > 0.0 && ms.is_finite(), "{measure} at {size}: {ms}");
        }
    }
    // The table names each measure with its median.
    assert!(text.contains("| abip_train_ms |"), "{text}");
    let out = saner(&["bench", "--points", "10"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("--points must be at least 64"),
        "{}",
        stderr(&out)
    );
}

/// The GPU benchmark script refuses a machine without an NVIDIA GPU before building anything,
/// and says what to run instead.
#[test]
fn bench_gpu_says_plainly_that_there_is_no_gpu() {
    let gpu = Command::new("nvidia-smi")
        .arg("-L")
        .output()
        .is_ok_and(|o| o.status.success() && !o.stdout.is_empty());
    if gpu {
        eprintln!("this machine has an NVIDIA GPU: the no-GPU refusal cannot be checked here");
        return;
    }
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/bench-gpu");
    // A PATH with the basic tools and no nvidia-smi, as on a machine without the driver.
    let out = Command::new("bash")
        .arg(&script)
        .env("PATH", "/usr/bin:/bin")
        .output()
        .expect("bash runs the script");
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("needs an NVIDIA GPU"), "{err}");
    assert!(err.contains("./scripts/run bench"), "{err}");
}

/// `scripts/setup` on a machine that lacks tools apt cannot install: it names each, says how
/// to get it, and installs nothing. The machine is this one with tools taken away: a PATH of
/// links to every program on it except `node` and `npm`, and (second run) a `python3` that
/// has no pip and a `node` that is Debian 12's 18 in front.
#[test]
fn scripts_setup_names_every_missing_tool_and_installs_nothing() {
    use std::os::unix::fs::{PermissionsExt, symlink};
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/setup");
    let dir = std::env::temp_dir().join(format!("saner-setup-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let stubs = dir.join("stubs");
    std::fs::create_dir_all(&stubs).expect("stubs");
    // Every PATH directory becomes a folder of links to its programs but `node` and `npm`
    // (wherever this machine keeps them), in the same order.
    let mut farms = Vec::new();
    for (i, entry) in std::env::var("PATH")
        .unwrap_or_default()
        .split(':')
        .filter(|p| !p.is_empty())
        .enumerate()
    {
        let farm = dir.join(format!("path-{i}"));
        std::fs::create_dir_all(&farm).expect("farm");
        if let Ok(programs) = std::fs::read_dir(entry) {
            for program in programs.flatten() {
                let name = program.file_name();
                if name != "node" && name != "npm" {
                    let _ = symlink(program.path(), farm.join(&name));
                }
            }
        }
        farms.push(farm.display().to_string());
    }
    let path_with = |first: &[&std::path::Path]| {
        let mut parts: Vec<String> = first.iter().map(|p| p.display().to_string()).collect();
        parts.extend(farms.iter().cloned());
        parts.join(":")
    };
    let run = |path: String| {
        Command::new("/usr/bin/bash")
            .arg(&script)
            .env("PATH", path)
            .output()
            .expect("bash runs the script")
    };

    let out = run(path_with(&[]));
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("nothing was installed"), "{err}");
    assert!(
        err.contains("- node: ") && err.contains("Node.js 20 or newer"),
        "{err}"
    );
    assert!(!err.contains("==>"), "it stopped before every step: {err}");

    let python = Command::new("bash")
        .args(["-c", "command -v python3"])
        .output()
        .expect("which python3");
    let python = String::from_utf8_lossy(&python.stdout).trim().to_owned();
    let write_stub = |name: &str, body: &str| {
        let file = stubs.join(name);
        std::fs::write(&file, body).expect("stub");
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    };
    write_stub(
        "python3",
        &format!(
            "#!/bin/sh\nif [ \"$1\" = -m ] && [ \"$2\" = pip ]; then echo 'No module named pip' >&2; exit 1; fi\nexec {python} \"$@\"\n"
        ),
    );
    write_stub("node", "#!/bin/sh\necho v18.19.0\n");
    write_stub("npm", "#!/bin/sh\necho 9.2.0\n");
    let out = run(path_with(&[&stubs]));
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("node 20 or newer: this one is v18.19.0"), "{err}");
    assert!(err.contains("pip for "), "{err}");
    assert!(!err.contains("==>"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A mistyped subcommand is refused by `scripts/run` itself, naming the valid ones, before
/// anything is set up or built, instead of reaching the main job as its arguments.
#[test]
fn scripts_run_refuses_an_unknown_subcommand_and_lists_the_valid_ones() {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/run");
    let out = Command::new("bash")
        .arg(&script)
        .arg("evl")
        .output()
        .expect("bash runs the script");
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("'evl' is not a subcommand"), "{err}");
    // Exactly saner's own subcommands, as its --help lists them.
    let listed: std::collections::BTreeSet<&str> = err
        .lines()
        .nth(1)
        .unwrap_or_default()
        .split_whitespace()
        .collect();
    let help = stdout(&saner(&["--help"]));
    let commands: std::collections::BTreeSet<&str> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(
        commands.contains("config") && commands.contains("train-policy"),
        "{help}"
    );
    assert_eq!(listed, commands, "scripts/run's list against saner --help");
    assert!(!err.contains("==>"), "nothing was set up or built: {err}");
}

/// RESULTS.md is what `saner metrics` recomputes from the committed seeds' results: every
/// row of its seeds table, and of each seed's Table 3, comes out of `results/` again.
#[test]
fn results_md_is_what_metrics_recomputes_from_the_committed_results() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let results_md = std::fs::read_to_string(root.join("RESULTS.md")).expect("RESULTS.md is committed");
    let mut seeds: Vec<_> = std::fs::read_dir(root.join("results"))
        .expect("results/ is committed")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("seed-") && n.ends_with(".json"))
        })
        .collect();
    seeds.sort();
    assert!(seeds.len() >= 3, "three seeds or more: {seeds:?}");
    let mut args = vec!["metrics".to_owned()];
    for s in &seeds {
        args.push("--from".to_owned());
        args.push(s.display().to_string());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = saner(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let table_rows: Vec<String> = stdout(&out)
        .lines()
        .filter(|l| {
            l.starts_with("| ")
                && !l.starts_with("| ---")
                && !l.starts_with("| task")
                && !l.starts_with("| method")
        })
        .map(str::to_owned)
        .collect();
    // Per seed, Table 3 and the comparison with the paper (five rows each), then the seeds
    // table's two methods.
    assert!(table_rows.len() >= seeds.len() * 10 + 2, "{}", stdout(&out));
    for row in &table_rows {
        assert!(
            results_md.contains(row.as_str()),
            "RESULTS.md lacks a row `saner metrics` recomputes: {row}\n(rerun the command in RESULTS.md and copy its output)"
        );
    }
}

#[test]
fn bad_namespaces_and_remappings_are_refused_before_anything_joins_dds() {
    let unknown = saner(&[
        "robot",
        "--check",
        "--remap",
        "/camera/colour/image_raw:=/my/camera",
    ]);
    assert!(!unknown.status.success());
    let text = stderr(&unknown);
    assert!(
        text.contains("/camera/colour/image_raw") && text.contains("/camera/color/image_raw"),
        "the unknown name and the known ones:\n{text}"
    );
    let malformed = saner(&["sim", "serve", "--remap", "/tf=/robot/tf"]);
    assert_eq!(malformed.status.code(), Some(2), "{}", stderr(&malformed));
    assert!(stderr(&malformed).contains("FROM:=TO"));
    let namespace = saner(&["robot", "--check", "--namespace", "/my robot"]);
    assert!(!namespace.status.success());
    assert!(
        stderr(&namespace).contains("only letters"),
        "{}",
        stderr(&namespace)
    );
}

#[test]
fn experiment_ewc_refuses_to_record_episodes_it_does_not_run() {
    let out = saner(&["experiment", "ewc", "--record", "/nonexistent/episodes"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("runs no episodes"), "{}", stderr(&out));
    assert!(!std::path::Path::new("/nonexistent/episodes").exists());
}

#[test]
fn an_experiment_that_cannot_start_leaves_no_results_folder() {
    let dir = fresh_dir("experiment-no-urdf");
    std::fs::create_dir_all(&dir).unwrap();
    for kind in ["sequential", "single", "ewc", "ablations"] {
        let out = dir.join(kind);
        let missing = dir.join("missing.urdf");
        let args = [
            "experiment",
            kind,
            "--urdf",
            missing.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        let run = saner(&args);
        assert!(!run.status.success(), "{kind}");
        assert!(
            stderr(&run).contains("missing.urdf"),
            "{kind} names the URDF: {}",
            stderr(&run)
        );
        assert!(!out.exists(), "{kind} left {}", out.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_experiment_sizes_are_refused_before_a_results_folder_exists() {
    let dir = fresh_dir("experiment-bad-sizes");
    std::fs::create_dir_all(&dir).unwrap();
    for (args, message) in [
        (&["single", "--seeds", "0"][..], "--seeds must be at least 1"),
        (&["sequential", "--seeds", "0"][..], "--seeds must be at least 1"),
        (&["single", "--target-shift", "0.9"][..], "--target-shift must be"),
        (
            &["sequential", "--colour-jitter", "2"][..],
            "--colour-jitter must be",
        ),
        (
            &[
                "sequential",
                "--target-shift",
                "0.05",
                "--target-shift-radius",
                "0",
            ][..],
            "--target-shift-radius must be",
        ),
    ] {
        let out = dir.join("results");
        let mut all = vec!["experiment"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let run = saner(&all);
        assert!(!run.status.success(), "{args:?}");
        assert!(stderr(&run).contains(message), "{args:?}: {}", stderr(&run));
        assert!(!out.exists(), "{args:?} left {}", out.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn saner_in(dir: &std::path::Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(args)
        .current_dir(dir)
        .env_remove("RUST_LOG")
        .env_remove("ROS_DOMAIN_ID")
        .output()
        .expect("the saner binary runs")
}

/// The line of `saner config show`'s output that sets `key`.
fn shown<'a>(text: &'a str, key: &str) -> &'a str {
    text.lines()
        .find(|l| l.starts_with(&format!("{key} = ")))
        .unwrap_or_else(|| panic!("no {key} in:\n{text}"))
}

#[test]
fn a_settings_file_sets_what_its_flags_would_and_a_flag_on_the_command_line_wins_or_narrows() {
    let dir = fresh_dir("config");
    std::fs::create_dir_all(dir.join("skills")).unwrap();
    std::fs::write(
        dir.join("saner.toml"),
        "[ros2]\ndomain_id = 67\nnamespace = \"/kitchen\"\nremap = [\"/camera/color/image_raw:=/my/camera\"]\n\
         [safety]\nworkspace_max = [0.45, -0.2, 0.3]\nmax_step = { lift = 0.1 }\n\
         [agent]\nlibrary = \"skills\"\ndevice = \"ndarray\"\nusers = \"team.json\"\n",
    )
    .unwrap();

    // The file in the current folder is read; each value says where it came from.
    let out = saner_in(&dir, &["config", "show", "--domain-id", "68"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.starts_with("# The settings in effect; the file read is saner.toml"),
        "{text}"
    );
    assert!(
        shown(&text, "domain_id").starts_with("domain_id = 68")
            && shown(&text, "domain_id").ends_with("# --domain-id")
    );
    assert!(
        shown(&text, "namespace").contains("\"/kitchen\"")
            && shown(&text, "namespace").ends_with("# saner.toml")
    );
    assert!(
        shown(&text, "interfaces").contains("[\"127.0.0.1\"]")
            && shown(&text, "interfaces").ends_with("# default")
    );
    let steps = shown(&text, "max_step");
    assert!(
        steps.starts_with("max_step = { lift = 0.1, arm = 0.3,") && steps.ends_with("# saner.toml"),
        "{steps}"
    );
    assert!(shown(&text, "library").contains(&dir.join("skills").display().to_string()));
    assert!(shown(&text, "device").starts_with("device = \"ndarray\""));
    // Safety flags combine with the file to the stricter, joint by joint and corner by corner
    // (a negative corner is one argument).
    let stricter = saner_in(
        &dir,
        &[
            "config",
            "show",
            "--max-step",
            "gripper=0.5",
            "--max-step",
            "lift=0.2",
            "--workspace-max",
            "0.4,-0.25,1.0",
            "--workspace-min",
            "-0.45,-1.1,0.1",
        ],
    );
    assert!(stricter.status.success(), "{}", stderr(&stricter));
    let stricter = stdout(&stricter);
    let steps = shown(&stricter, "max_step");
    assert!(steps.starts_with("max_step = { lift = 0.1, arm = 0.3, wrist_yaw = 1.2, wrist_pitch = 1.2, wrist_roll = 1.2, gripper = 0.5,"), "{steps}");
    assert!(
        steps.ends_with("# saner.toml and --max-step, the stricter"),
        "{steps}"
    );
    assert!(
        shown(&stricter, "workspace_max").starts_with("workspace_max = [0.4, -0.25, 0.3]"),
        "{stricter}"
    );
    assert!(
        shown(&stricter, "workspace_min").starts_with("workspace_min = [-0.45, -1.1, 0.1]")
            && shown(&stricter, "workspace_min").ends_with("# --workspace-min")
    );
    // What show prints is a settings file itself: read back from another folder, it gives the
    // same settings, every key.
    std::fs::create_dir_all(dir.join("elsewhere")).unwrap();
    std::fs::write(dir.join("elsewhere/shown.toml"), &text).unwrap();
    let again = saner_in(
        &dir,
        &[
            "--config",
            "elsewhere/shown.toml",
            "config",
            "show",
            "--domain-id",
            "68",
        ],
    );
    assert!(again.status.success(), "{}", stderr(&again));
    let again = stdout(&again);
    for key in [
        "domain_id",
        "interfaces",
        "namespace",
        "remap",
        "urdf",
        "ik_position_tolerance",
        "ik_angle_tolerance",
        "workspace_min",
        "workspace_max",
        "max_step",
        "library",
        "device",
        "http",
        "users",
    ] {
        let value = |t: &str| shown(t, key).split('#').next().map(str::trim).map(str::to_owned);
        assert_eq!(value(&again), value(&text), "{key}");
    }

    // A real command takes the file's namespace and remapping; a flag wins over the file.
    let check = saner_in(&dir, &["robot", "--check", "--seconds", "0.2"]);
    let names = stdout(&check);
    assert!(
        names.contains("  /my/camera ") && names.contains("/kitchen/stretch/joint_states"),
        "{names}"
    );
    let check = saner_in(
        &dir,
        &["robot", "--check", "--seconds", "0.2", "--namespace", "/other"],
    );
    assert!(
        stdout(&check).contains("/other/stretch/joint_states"),
        "{}",
        stdout(&check)
    );

    // The file's safety bounds reach the simulated robot: a box under the oven's handle stops
    // the expert at its first step, a flag cannot widen it again, and without the file the
    // expert goes through.
    let eval = [
        "sim",
        "eval",
        "--policy",
        "expert",
        "--task",
        "open-oven",
        "--setting",
        "demo-0",
        "--trials",
        "1",
        "--width",
        "160",
    ];
    let narrowed = saner_in(&dir, &eval);
    assert!(narrowed.status.success(), "{}", stderr(&narrowed));
    assert!(
        stdout(&narrowed).contains("open-oven demo-0: 0.00"),
        "{}",
        stdout(&narrowed)
    );
    let widened = saner_in(&dir, &[&eval[..], &["--workspace-max", "0.45,-0.2,1.4"]].concat());
    assert!(
        stdout(&widened).contains("open-oven demo-0: 0.00"),
        "{}",
        stdout(&widened)
    );
    std::fs::write(dir.join("elsewhere/empty.toml"), "").unwrap();
    let unbounded = saner_in(
        &dir,
        &[&["--config", "elsewhere/empty.toml"][..], &eval[..]].concat(),
    );
    assert!(
        stdout(&unbounded).contains("open-oven demo-0: 1.00"),
        "{}",
        stdout(&unbounded)
    );
    // A flag a parent command holds for its subcommands (`users --users`) is set too.
    let mut add = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(["users", "add", "bob", "--role", "viewer", "--password-stdin"])
        .current_dir(&dir)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    use std::io::Write;
    add.stdin
        .take()
        .unwrap()
        .write_all(b"correct horse battery\n")
        .unwrap();
    assert!(add.wait_with_output().unwrap().status.success());
    assert!(
        std::fs::read_to_string(dir.join("team.json"))
            .unwrap()
            .contains("\"bob\"")
    );
    let wider = saner_in(&dir, &[&eval[..], &["--workspace-max", "0.45,-0.2,1.6"]].concat());
    assert!(!wider.status.success());
    assert!(
        stderr(&wider).contains("reaches outside the default"),
        "{}",
        stderr(&wider)
    );
}

#[test]
fn a_bad_settings_file_stops_every_command_naming_the_key_and_the_file() {
    let dir = fresh_dir("config-bad");
    std::fs::create_dir_all(&dir).unwrap();
    for (text, expected) in [
        (
            "[ros2]\ndomian_id = 3\n",
            "bad.toml: unknown key `ros2.domian_id`; [ros2] holds domain_id, interfaces, namespace, remap",
        ),
        (
            "[ros2]\ndomain_id = \"3\"\n",
            "bad.toml: `ros2.domain_id` must be an integer from 0 to 232, found the string \"3\"",
        ),
        (
            "[agent]\nhttp = 8080\n",
            "bad.toml: `agent.http` must be a string, found the integer 8080",
        ),
        (
            "[safety]\nmax_step = { lift = 0.9 }\n",
            "the largest step of joint_lift, 0.9, is above the default 0.3",
        ),
        ("[robot\n", "bad.toml: not valid TOML"),
    ] {
        std::fs::write(dir.join("bad.toml"), text).unwrap();
        // `demos list` takes none of the keys: the file is still checked whole, and nothing is made.
        let out = saner_in(&dir, &["--config", "bad.toml", "demos", "list", "made-here"]);
        assert_eq!(out.status.code(), Some(1), "{text:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(expected), "{text:?}: {}", stderr(&out));
        assert!(!dir.join("made-here").exists());
    }
    let missing = saner_in(&dir, &["config", "show", "--config", "nowhere.toml"]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(
        stderr(&missing).contains("nowhere.toml: No such file"),
        "{}",
        stderr(&missing)
    );
}
