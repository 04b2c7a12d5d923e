//! The page in a real browser: Debian's Chromium, driven by playwright-core
//! (`tests/browser/page.mjs`), against `saner serve` running the simulated kitchen. The page
//! links, shows the cloud and the active module the agent published, colours by attention,
//! and a keyframe toggled and a task named in the page arrive on disk. Screenshots are kept
//! under the test's target folder (the path is printed).

use futures::{SinkExt, StreamExt};
use saner_shared::labels::Labels;
use saner_shared::wire::messages::{JsonMessage, ModulesStatus};
use saner_shared::wire::remote_api::{ClientFrame, ClientMessage, Locality, ServerFrame, ServerMessage};
use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Agent(Child);

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Every module name the agent published as active, collected by a second client through the
/// same front while the browser runs.
async fn watch_modules(url: String, names: std::sync::Arc<std::sync::Mutex<BTreeSet<String>>>) {
    let Ok((mut ws, _)) = tokio_tungstenite::connect_async(url).await else {
        return;
    };
    let sub = ClientFrame::new(ClientMessage::DeclareSubscriber {
        id: 1,
        key: "saner/browser-test/modules".into(),
        origin: Locality::Any,
    });
    if ws.send(Message::Binary(sub.encode().into())).await.is_err() {
        return;
    }
    while let Some(Ok(m)) = ws.next().await {
        let Message::Binary(b) = m else { continue };
        if let Ok(ServerFrame {
            message: ServerMessage::Sample(s),
            ..
        }) = ServerFrame::decode(&b)
            && let Ok(status) = ModulesStatus::decode(&s.payload)
        {
            let mut names = names.lock().expect("not poisoned");
            names.extend(status.modules.into_iter().filter(|m| m.active).map(|m| m.name));
        }
    }
}

/// Run one of `tests/browser/`'s drivers in Chromium with `env`; the JSON it printed last as
/// `RESULT …`, which must carry no `error`.
fn run_driver(script: &str, artifacts: &Path, env: &[(&str, &str)]) -> serde_json::Value {
    let chromium = std::env::var("SANER_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    let driver = repo().join("tests/browser");
    assert!(
        driver.join("node_modules/playwright-core").exists(),
        "playwright-core is not installed: run scripts/setup"
    );
    let started = Instant::now();
    let output = Command::new("node")
        .arg(driver.join(script))
        .current_dir(&driver)
        .envs(env.iter().copied())
        .env("SANER_ARTIFACTS", artifacts)
        .env("CHROMIUM", &chromium)
        .output()
        .expect("node runs the driver");
    let text = String::from_utf8_lossy(&output.stdout);
    eprintln!("{text}{}", String::from_utf8_lossy(&output.stderr));
    eprintln!(
        "browser run: {:.1} s; screenshots in {}",
        started.elapsed().as_secs_f64(),
        artifacts.display()
    );
    let result: serde_json::Value = text
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .and_then(|j| serde_json::from_str(j).ok())
        .expect("the driver printed its result");
    assert!(result.get("error").is_none(), "the page failed: {result}");
    result
}

/// `saner serve` on the simulated kitchen (one task, a few training steps, small frames) on a
/// loopback `port`, with `extra` arguments; the agent, its URL, and the lines it printed
/// before the URL.
fn serve(robot: &str, port: u16, demos: &Path, extra: &[&std::ffi::OsStr]) -> (Agent, String, Vec<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args([
            "serve",
            "--robot",
            robot,
            "--tasks",
            "bottle-to-sink",
            "--train-steps",
            "8",
        ])
        .args(["--width", "160", "--points", "20000", "--device", "ndarray"])
        .arg("--http")
        .arg(format!("127.0.0.1:{port}"))
        .arg("--demos")
        .arg(demos)
        .arg("--www")
        .arg(built_www())
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("saner serve starts");
    let stdout = child.stdout.take().expect("stdout");
    let agent = Agent(child);
    let mut before = Vec::new();
    for line in BufReader::new(stdout).lines() {
        let line = line.expect("a line");
        if let Some(url) = line.strip_prefix("Saner supervisor page: ") {
            return (agent, url.to_owned(), before);
        }
        before.push(line);
    }
    panic!("saner serve ended without printing its URL: {before:?}");
}

/// The built page's folder; the tests need `scripts/build-web` to have run.
fn built_www() -> PathBuf {
    let www = repo().join("www");
    assert!(
        www.join("pkg/saner_web.js").exists(),
        "the page is not built: run scripts/build-web (scripts/test does)"
    );
    www
}

#[test]
fn the_page_in_chromium_shows_the_agent_and_labels_reach_the_disk() {
    built_www();
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("browser");
    let _ = std::fs::remove_dir_all(&work);
    let demos = work.join("demos");
    let artifacts = work.join("screenshots");
    std::fs::create_dir_all(&artifacts).expect("folders");
    let port = saner_native::link::free_loopback_port().expect("a port");

    let (agent, url, _) = serve("browser-test", port, &demos, &[]);

    let runtime = tokio::runtime::Runtime::new().expect("a runtime");
    let names = std::sync::Arc::new(std::sync::Mutex::new(BTreeSet::new()));
    runtime.spawn(watch_modules(
        format!("ws://127.0.0.1:{port}/link"),
        names.clone(),
    ));

    let result = run_driver("page.mjs", &artifacts, &[("SANER_URL", &url)]);

    assert!(result["pointCount"].as_u64().unwrap_or(0) > 0, "{result}");
    let active = result["activeModule"].as_str().unwrap_or_default().to_owned();
    // The watcher subscribed after the page's first modules message, so give it a moment.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !names.lock().expect("not poisoned").contains(&active) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        names.lock().expect("not poisoned").contains(&active),
        "the page shows {active:?}; the agent published {:?}",
        names.lock().expect("not poisoned")
    );
    assert_eq!(result["viewProblem"], "", "WebGL2 is there: {result}");
    assert!(
        result["legend"]
            .as_str()
            .unwrap_or_default()
            .contains("action stream")
    );
    assert_eq!(result["viewSteady"], true, "paused, the view holds still");
    assert_eq!(
        result["viewChanged"], true,
        "attention colouring changes the view"
    );

    // On disk: the task the page named, and the keyframe it toggled.
    let recording = demos.join(result["recording"].as_str().expect("a recording"));
    let labels = Labels::from_json(&std::fs::read(recording.join("labels.json")).expect("labels.json"))
        .expect("valid labels");
    assert_eq!(labels.task.as_deref(), Some("wipe-counter"));
    assert_eq!(result["taskAfterReload"], "wipe-counter");
    let stamp: u64 = result["frameInfo"]
        .as_str()
        .and_then(|f| f.split("stamp ").nth(1))
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("the frame's stamp");
    let marked_after = result["markedAfter"].as_bool().expect("a bool");
    assert_ne!(Some(marked_after), result["markedBefore"].as_bool());
    assert_eq!(labels.keyframes.contains(&stamp), marked_after, "{labels:?}");
    assert!(
        labels
            .history
            .iter()
            .any(|h| h.by.ends_with("via page") && h.what.contains("wipe-counter"))
    );
    assert!(artifacts.join("page.png").exists());
    assert_eq!(
        (result["stopped"].as_bool(), result["resumed"].as_bool()),
        (Some(true), Some(true))
    );
    drop(agent);
}

/// `saner users add NAME --role R --password-stdin --users FILE`.
fn add_user(users: &Path, name: &str, role: &str, password: &str) {
    use std::io::Write;
    let mut child = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(["users", "--users"])
        .arg(users)
        .args(["add", name, "--role", role, "--password-stdin"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("saner users runs");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(format!("{password}\n").as_bytes())
        .expect("the password");
    let out = child.wait_with_output().expect("saner users ends");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
}

/// Every file under `dir` with its bytes, to tell whether anything changed on disk.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_owned()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("a folder").flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                files.push((path.clone(), std::fs::read(&path).unwrap_or_default()));
            }
        }
    }
    files.sort();
    files
}

#[test]
fn over_tls_each_role_signs_in_and_gets_what_it_may() {
    use saner_shared::wire::keys::{RequestKey, RobotKeys};
    use saner_shared::wire::messages::{Request, RequestBody};
    use saner_shared::wire::remote_api::{Encoding, Qos};
    built_www();
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("browser-tls");
    let _ = std::fs::remove_dir_all(&work);
    let demos = work.join("demos");
    let artifacts = work.join("screenshots");
    std::fs::create_dir_all(&artifacts).expect("folders");
    let users = work.join("access").join("users.json");
    let password = "correct horse battery staple";
    for role in ["viewer", "labeler", "operator"] {
        add_user(&users, role, role, password);
    }
    let listed = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args(["users", "--users"])
        .arg(&users)
        .arg("list")
        .output()
        .expect("saner users list");
    let listed = String::from_utf8_lossy(&listed.stdout).into_owned();
    for role in ["viewer", "labeler", "operator"] {
        assert!(
            listed.lines().any(|l| l.starts_with(role) && l.ends_with(role)),
            "{listed}"
        );
    }
    assert!(!std::fs::read_to_string(&users).expect("users").contains(password));

    let port = saner_native::link::free_loopback_port().expect("a port");
    let robot = "tls-test";
    let (agent, url, printed) = serve(
        robot,
        port,
        &demos,
        &["--login".as_ref(), "--users".as_ref(), users.as_os_str()],
    );
    let fingerprint = printed
        .iter()
        .find_map(|l| l.split_once("SHA-256 fingerprint: ").map(|(_, f)| f.to_owned()));
    assert!(url.starts_with("https://"), "{url}");
    let printed = fingerprint.expect("the certificate's fingerprint is printed");
    let pem = std::fs::read(users.with_file_name("tls-cert.pem")).expect("the generated certificate");
    use rustls_pki_types::pem::PemObject;
    let der = rustls_pki_types::CertificateDer::from_pem_slice(&pem).expect("a certificate");
    assert_eq!(printed, saner_native::link::tls::fingerprint(der.as_ref()));

    // The viewer's forged request names a recording the agent holds: the last by name, as
    // the labeller below opens the first the page lists (the page sorts them by name).
    let deadline = Instant::now() + Duration::from_secs(120);
    let target = loop {
        let mut names: Vec<String> = std::fs::read_dir(&demos)
            .map(|d| {
                d.flatten()
                    .filter(|e| e.path().is_dir())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| !n.starts_with('.'))
                    .collect()
            })
            .unwrap_or_default();
        names.sort();
        if names.len() >= 2 {
            break names.pop().expect("two names");
        }
        assert!(
            Instant::now() < deadline,
            "not two recordings in {}",
            demos.display()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let keys = RobotKeys::new(robot).expect("a name");
    let forged = ClientFrame::new(ClientMessage::Put {
        key: keys.request(RequestKey::Label),
        payload: Request {
            id: 99,
            body: RequestBody::Label {
                name: target.clone(),
                task: Some("named-by-viewer".into()),
                mark: vec![],
                unmark: vec![],
                verdict: None,
                by: None,
            },
        }
        .encode(),
        encoding: Encoding::json(),
        attachment: None,
        timestamp: None,
        qos: Qos::default(),
    })
    .encode();
    let hex: String = forged.iter().map(|b| format!("{b:02x}")).collect();
    // A recording is renamed into place whole, so what is there now is complete.
    let before = snapshot(&demos.join(&target));

    let result = run_driver(
        "access.mjs",
        &artifacts,
        &[
            ("SANER_URL", &url),
            ("SANER_PASSWORD", password),
            ("SANER_FORGED_LABEL", &hex),
        ],
    );

    assert_eq!(result["loginUrl"], "/login", "no cookie: the login page");
    assert_eq!(result["linkWithoutSession"], "refused");
    assert_eq!(result["wrongPassword"], "wrong name or password");
    assert!(result["viewerPoints"].as_u64().unwrap_or(0) > 0, "{result}");
    assert_eq!(result["viewerRole"], "viewer");
    assert_eq!(
        (&result["viewerSaveDisabled"], &result["viewerStopDisabled"]),
        (&serde_json::Value::Bool(true), &serde_json::Value::Bool(true))
    );
    let refusal = result["viewerRefusal"].as_str().unwrap_or_default();
    assert!(refusal.contains("a viewer may not publish"), "{refusal}");
    assert_eq!(result["afterLogout"], "/login");
    let after = snapshot(&demos.join(&target));
    assert_eq!(before, after, "the viewer's label changed nothing on disk");

    assert_eq!(result["labelerStopDisabled"], true);
    let labelled = result["recording"].as_str().expect("a recording");
    assert_ne!(
        labelled, target,
        "the labeller works on another recording than the forged request"
    );
    let recording = demos.join(labelled);
    let labels = Labels::from_json(&std::fs::read(recording.join("labels.json")).expect("labels.json"))
        .expect("valid labels");
    assert_eq!(labels.task.as_deref(), Some("named-by-labeler"));
    assert!(
        labels.history.iter().any(|h| h.by == "labeler via page"),
        "the change is signed by the signed-in user: {:?}",
        labels.history
    );
    assert_eq!(result["operatorStopped"], true);
    drop(agent);
}
