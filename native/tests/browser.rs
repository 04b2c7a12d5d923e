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

#[test]
fn the_page_in_chromium_shows_the_agent_and_labels_reach_the_disk() {
    let www = repo().join("www");
    assert!(
        www.join("pkg/saner_web.js").exists(),
        "the page is not built: run scripts/build-web (scripts/test does)"
    );
    let chromium = std::env::var("SANER_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    let driver = repo().join("tests/browser");
    assert!(
        driver.join("node_modules/playwright-core").exists(),
        "playwright-core is not installed: run scripts/setup"
    );
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("browser");
    let _ = std::fs::remove_dir_all(&work);
    let demos = work.join("demos");
    let artifacts = work.join("screenshots");
    std::fs::create_dir_all(&artifacts).expect("folders");
    let port = saner_native::link::free_loopback_port().expect("a port");

    let mut child = Command::new(env!("CARGO_BIN_EXE_saner"))
        .args([
            "serve",
            "--robot",
            "browser-test",
            "--tasks",
            "bottle-to-sink",
            "--train-steps",
            "8",
        ])
        .args(["--width", "160", "--points", "20000", "--device", "ndarray"])
        .arg("--http")
        .arg(format!("127.0.0.1:{port}"))
        .arg("--demos")
        .arg(&demos)
        .arg("--www")
        .arg(&www)
        .stdout(Stdio::piped())
        .spawn()
        .expect("saner serve starts");
    let stdout = child.stdout.take().expect("stdout");
    let agent = Agent(child);
    let mut lines = BufReader::new(stdout).lines();
    let url = loop {
        let line = lines.next().expect("saner serve prints its URL").expect("a line");
        if let Some(url) = line.strip_prefix("Saner supervisor page: ") {
            break url.to_owned();
        }
    };

    let runtime = tokio::runtime::Runtime::new().expect("a runtime");
    let names = std::sync::Arc::new(std::sync::Mutex::new(BTreeSet::new()));
    runtime.spawn(watch_modules(
        format!("ws://127.0.0.1:{port}/link"),
        names.clone(),
    ));

    let started = Instant::now();
    let output = Command::new("node")
        .arg(driver.join("page.mjs"))
        .current_dir(&driver)
        .env("SANER_URL", &url)
        .env("SANER_ARTIFACTS", &artifacts)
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
