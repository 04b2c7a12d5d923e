//! The settings file's checks, each message as a user reads it.

use super::*;

fn parse_text(text: &str) -> Result<ConfigFile, ConfigError> {
    parse(Path::new("/etc/saner/saner.toml"), text)
}

fn error(text: &str) -> String {
    match parse_text(text) {
        Ok(file) => panic!("accepted {text:?} as {file:?}"),
        Err(e) => e.to_string(),
    }
}

fn flags(file: &ConfigFile) -> Vec<(String, Vec<String>)> {
    file.settings
        .iter()
        .map(|s| (s.key.flag.to_owned(), s.values.clone()))
        .collect()
}

#[test]
fn every_key_becomes_its_flags_arguments_in_the_keys_order() {
    let file = parse_text(
        r#"
        [agent]
        device = "ndarray"
        http = "0.0.0.0:8443"
        [safety]
        workspace_max = [0.4, -0.25, 1]
        max_step = { lift = 0.1, gripper = 0.5 }
        [ros2]
        remap = ["/camera/color/image_raw:=/my/camera", "/saner/status:=agent_status"]
        domain_id = 7
        interfaces = ["10.0.0.5", "127.0.0.1"]
        namespace = "/kitchen"
        [robot]
        ik_angle_tolerance = 1
        "#,
    )
    .unwrap();
    assert_eq!(
        flags(&file),
        [
            ("domain-id", vec!["7"]),
            ("dds-interface", vec!["10.0.0.5", "127.0.0.1"]),
            ("namespace", vec!["/kitchen"]),
            (
                "remap",
                vec![
                    "/camera/color/image_raw:=/my/camera",
                    "/saner/status:=agent_status"
                ]
            ),
            ("ik-angle-tolerance", vec!["1"]),
            ("workspace-max", vec!["0.4,-0.25,1"]),
            ("max-step", vec!["gripper=0.5", "lift=0.1"]),
            ("device", vec!["ndarray"]),
            ("http", vec!["0.0.0.0:8443"]),
        ]
        .map(|(f, v)| (f.to_owned(), v.into_iter().map(str::to_owned).collect::<Vec<_>>()))
    );
    assert!(parse_text("").unwrap().settings.is_empty());
}

#[test]
fn the_dds_keys_never_reach_the_simulated_robot_nor_the_library_a_training_run() {
    let key = |name: &str| KEYS.iter().find(|k| k.name == name).unwrap();
    for name in ["domain_id", "interfaces", "namespace", "remap"] {
        assert!(key(name).applies_to("robot") && key(name).applies_to("serve"));
        assert!(!key(name).applies_to("sim serve"), "{name}");
    }
    assert!(!key("library").applies_to("train") && key("library").applies_to("serve"));
    assert!(!key("device").applies_to("train-policy") && key("device").applies_to("experiment sequential"));
    assert!(
        KEYS.iter()
            .filter(|k| k.combines_with_its_flag())
            .all(|k| k.section == "safety")
    );
}

#[test]
fn paths_are_taken_from_the_files_folder_and_must_exist() {
    let dir = crate::store::tests::tempdir();
    std::fs::write(dir.join("stretch.urdf"), "<robot/>").unwrap();
    std::fs::create_dir(dir.join("skills")).unwrap();
    let file = parse(
        &dir.join("saner.toml"),
        "[robot]\nurdf = \"stretch.urdf\"\n[agent]\nlibrary = \"skills\"\nusers = \"users.json\"\n",
    )
    .unwrap();
    let paths: Vec<PathBuf> = file
        .settings
        .iter()
        .map(|s| PathBuf::from(&s.values[0]))
        .collect();
    assert_eq!(
        paths,
        [
            dir.join("stretch.urdf"),
            dir.join("skills"),
            dir.join("users.json")
        ]
    );
    let missing = parse(&dir.join("saner.toml"), "[robot]\nurdf = \"other.urdf\"\n").unwrap_err();
    assert!(
        missing.to_string().contains("`robot.urdf` names ")
            && missing.to_string().contains("other.urdf, which is not a file"),
        "{missing}"
    );
    let missing = parse(&dir.join("saner.toml"), "[agent]\nlibrary = \"stretch.urdf\"\n").unwrap_err();
    assert!(missing.to_string().contains("which is not a folder"), "{missing}");
}

#[test]
fn unknown_sections_and_keys_are_refused_naming_them_and_the_file() {
    let e = error("[ros]\ndomain_id = 3\n");
    assert!(
        e.starts_with(
            "/etc/saner/saner.toml: unknown section [ros]; the sections are ros2, robot, safety, agent"
        ),
        "{e}"
    );
    let e = error("[ros2]\ndomian_id = 3\n");
    assert!(
        e.starts_with("/etc/saner/saner.toml: unknown key `ros2.domian_id`; [ros2] holds domain_id, interfaces, namespace, remap"),
        "{e}"
    );
    let e = error("domain_id = 3\n");
    assert!(
        e.contains("`domain_id` is outside every section; keys go under [ros2, robot, safety, agent]"),
        "{e}"
    );
}

#[test]
fn wrong_types_and_values_are_refused_naming_the_key() {
    for (text, expected) in [
        (
            "[ros2]\ndomain_id = \"3\"",
            "`ros2.domain_id` must be an integer from 0 to 232, found the string \"3\"",
        ),
        (
            "[ros2]\ndomain_id = 300",
            "`ros2.domain_id` must be between 0 and 232, not 300",
        ),
        (
            "[ros2]\ninterfaces = \"10.0.0.5\"",
            "`ros2.interfaces` must be a list of strings, found the string",
        ),
        (
            "[ros2]\ninterfaces = [\"10.0.0\"]",
            "`ros2.interfaces` \"10.0.0\": invalid IP address syntax",
        ),
        (
            "[ros2]\ninterfaces = []",
            "`ros2.interfaces` must list at least one",
        ),
        ("[ros2]\nnamespace = \"/kitchen//a\"", "`ros2.namespace`"),
        ("[ros2]\nremap = [\"/camera/color/image_raw\"]", "`ros2.remap`"),
        ("[ros2]\nremap = [\"/no/such/topic:=/x\"]", "`ros2.remap`"),
        (
            "[robot]\nik_position_tolerance = -0.01",
            "`robot.ik_position_tolerance` must be a positive number, not -0.01",
        ),
        (
            "[robot]\nik_angle_tolerance = true",
            "must be a positive number, found the boolean true",
        ),
        (
            "[robot]\nurdf = 3",
            "`robot.urdf` must be a file's path, found the integer 3",
        ),
        (
            "[safety]\nworkspace_min = [0, 1]",
            "`safety.workspace_min` must be [x, y, z] in metres, found a list",
        ),
        (
            "[safety]\nworkspace_min = [-0.6, -1.0, 0.1]",
            "reaches outside the default [-0.45, 0.45] m",
        ),
        (
            "[safety]\nworkspace_min = [0.3, -1.0, 0.1]\nworkspace_max = [0.2, -0.3, 1.0]",
            "is not a range of numbers",
        ),
        (
            "[safety]\nmax_step = { elbow = 0.1 }",
            "`safety.max_step` has no joint \"elbow\"",
        ),
        (
            "[safety]\nmax_step = { lift = 0.5 }",
            "the largest step of joint_lift, 0.5, is above the default 0.3",
        ),
        (
            "[safety]\nmax_step = { lift = \"fast\" }",
            "lift must be a positive number, found the string \"fast\"",
        ),
        (
            "[agent]\ndevice = \"tpu\"",
            "`agent.device` \"tpu\" is not a device; one of auto, flex, ndarray, wgpu",
        ),
        (
            "[agent]\nhttp = \"localhost\"",
            "`agent.http` \"localhost\": invalid socket address syntax",
        ),
        ("[agent\n", "/etc/saner/saner.toml: not valid TOML"),
    ] {
        let e = error(text);
        assert!(e.contains(expected), "{text:?} gave {e:?}, not {expected:?}");
        assert!(e.starts_with("/etc/saner/saner.toml: "), "{e}");
    }
}
