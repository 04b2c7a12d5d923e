//! The DOM and socket glue of the page (wasm32 only).
//!
//! Kept whole: one function per element of `www/index.html` that the page wires, in the
//! order the page shows them, so the file reads side by side with the markup.

use crate::model::{Changed, ColourMode, LinkState, Model, vertices};
use crate::view::{View, markers};
use saner_shared::labels::Verdict;
use saner_shared::wire::access::{LinkInfo, Role};
use saner_shared::wire::keys::RequestKey;
use saner_shared::wire::messages::{Command, CommandAction, JsonMessage, Request, RequestBody};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;
use web_sys::{
    BinaryType, Document, Element, HtmlCanvasElement, HtmlInputElement, HtmlSelectElement, MessageEvent,
    WebSocket, XmlHttpRequest,
};

/// zenoh-ts waits while this much is queued; so does the page.
const MAX_BUFFERED: u32 = 2 << 20;

struct App {
    model: Model,
    socket: Option<WebSocket>,
    view: Option<View>,
    colour: ColourMode,
    cloud_dirty: bool,
    draws: VecDeque<f64>,
    reconnect_delay_ms: i32,
    /// Frame of the open recording shown on the slider.
    frame_index: u32,
    drag: Option<(i32, i32, bool)>,
    /// The camera has been aimed at the first cloud.
    fitted: bool,
    /// One frame request at a time: a slider drag sends the latest index when the last
    /// answer arrives, instead of hundreds of requests.
    frame_in_flight: bool,
    frame_pending: Option<u32>,
}

thread_local! {
    static APP: RefCell<Option<Rc<RefCell<App>>>> = const { RefCell::new(None) };
}

fn document() -> Document {
    web_sys::window()
        .and_then(|w| w.document())
        .expect("a page has a document")
}

fn el(id: &str) -> Option<Element> {
    document().get_element_by_id(id)
}

fn set_text(id: &str, text: &str) {
    if let Some(e) = el(id) {
        e.set_text_content(Some(text));
    }
}

fn set_html(id: &str, html: &str) {
    if let Some(e) = el(id) {
        e.set_inner_html(html);
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&#39;")
}

fn now_ms() -> f64 {
    js_sys::Date::now()
}

fn perf_ms() -> f64 {
    web_sys::window()
        .and_then(|w| w.performance())
        .map(|p| p.now())
        .unwrap_or_else(now_ms)
}

fn on<E: wasm_bindgen::convert::FromWasmAbi + 'static>(
    target: &web_sys::EventTarget,
    event: &str,
    f: impl FnMut(E) + 'static,
) {
    let closure = Closure::<dyn FnMut(E)>::new(f);
    let _ = target.add_event_listener_with_callback(event, closure.as_ref().unchecked_ref());
    // The page lives as long as its listeners.
    closure.forget();
}

fn on_id<E: wasm_bindgen::convert::FromWasmAbi + 'static>(id: &str, event: &str, f: impl FnMut(E) + 'static) {
    if let Some(e) = el(id) {
        on(&e, event, f);
    }
}

pub fn start() -> Result<(), JsValue> {
    let view = el("view")
        .and_then(|c| c.dyn_into::<HtmlCanvasElement>().ok())
        .map(View::new)
        .transpose()
        .unwrap_or_else(|e| {
            set_text(
                "view-problem",
                &format!("No 3D view: {e}. The panels still work."),
            );
            None
        });
    let app = Rc::new(RefCell::new(App {
        // Pages share the reply key: a random base keeps their request ids apart.
        model: Model::with_request_base((js_sys::Math::random() * 9.0e15) as u64),
        socket: None,
        view,
        colour: ColourMode::Rgb,
        cloud_dirty: false,
        draws: VecDeque::new(),
        reconnect_delay_ms: 500,
        frame_index: 0,
        drag: None,
        fitted: false,
        frame_in_flight: false,
        frame_pending: None,
    }));
    APP.with(|a| *a.borrow_mut() = Some(app.clone()));
    wire_controls(&app);
    load_link_info(&app);
    animate(app);
    Ok(())
}

fn link_url() -> String {
    let location = document().location().expect("a location");
    let scheme = if location.protocol().ok().as_deref() == Some("https:") {
        "wss"
    } else {
        "ws"
    };
    format!("{scheme}://{}/link", location.host().unwrap_or_default())
}

/// Ask the agent which robot it serves and who this page is, then link. Without a session the
/// agent answers 401 and the page goes to the login.
fn load_link_info(app: &Rc<RefCell<App>>) {
    let Ok(xhr) = XmlHttpRequest::new() else {
        return;
    };
    if xhr.open_with_async("GET", "/link-info", true).is_err() {
        return;
    }
    let done = {
        let app = app.clone();
        let xhr = xhr.clone();
        Closure::once_into_js(move || {
            let status = xhr.status().unwrap_or(0);
            if status == 401 {
                if let Some(w) = web_sys::window() {
                    let _ = w.location().assign("/login");
                }
                return;
            }
            let info = (status == 200)
                .then(|| xhr.response_text().ok().flatten())
                .flatten()
                .map(|t| LinkInfo::decode(t.as_bytes()));
            match info {
                Some(Ok(info)) => {
                    let known = app.borrow_mut().model.set_link_info(&info);
                    show_access(&app.borrow().model);
                    if known {
                        connect(&app);
                    }
                }
                other => {
                    let why = match other {
                        Some(Err(e)) => e.to_string(),
                        _ => format!("HTTP {status}"),
                    };
                    set_text("link-status", &format!("no link info ({why}), retrying"));
                    app.borrow_mut().model.link = LinkState::Closed;
                    schedule_reconnect(&app);
                }
            }
        })
    };
    xhr.set_onloadend(Some(done.unchecked_ref()));
    if xhr.send().is_err() {
        app.borrow_mut().model.link = LinkState::Closed;
        schedule_reconnect(app);
    }
}

/// Grey out what the page's role may not do, and say who is signed in.
fn show_access(model: &Model) {
    let role = model.role.unwrap_or(Role::Viewer);
    if let Ok(list) = document().query_selector_all("[data-needs]") {
        for i in 0..list.length() {
            let Some(e) = list.item(i).and_then(|n| n.dyn_into::<Element>().ok()) else {
                continue;
            };
            let needs = e.get_attribute("data-needs").and_then(|n| Role::parse(&n));
            if needs.is_some_and(|n| role < n) {
                let _ = e.set_attribute("disabled", "");
                let _ = e.set_attribute(
                    "title",
                    &format!("needs the {} role", needs.map_or("", Role::name)),
                );
            } else {
                let _ = e.remove_attribute("disabled");
            }
        }
    }
    if let Some(user) = &model.user {
        set_text("user", user);
        set_text("role", role.name());
        if let Some(e) = el("signed-in") {
            let _ = e.remove_attribute("hidden");
        }
    }
}

fn show_link(model: &Model) {
    let text = match model.link {
        LinkState::Connecting => "connecting…",
        LinkState::Open => "linked",
        LinkState::Closed => "disconnected, retrying",
    };
    set_text("link-status", text);
    if let Some(e) = el("link-status") {
        let _ = e.set_attribute("data-state", text.split(',').next().unwrap_or(text));
    }
}

fn connect(app: &Rc<RefCell<App>>) {
    let socket = match WebSocket::new(&link_url()) {
        Ok(s) => s,
        Err(_) => {
            schedule_reconnect(app);
            return;
        }
    };
    socket.set_binary_type(BinaryType::Arraybuffer);
    {
        let app = app.clone();
        let s = socket.clone();
        on::<web_sys::Event>(&socket, "open", move |_| {
            let mut a = app.borrow_mut();
            a.model.link = LinkState::Open;
            a.reconnect_delay_ms = 500;
            for f in a.model.opening_frames() {
                let _ = s.send_with_u8_array(&f);
            }
            show_link(&a.model);
        });
    }
    {
        let app = app.clone();
        on::<MessageEvent>(&socket, "message", move |e| {
            let Ok(buffer) = e.data().dyn_into::<js_sys::ArrayBuffer>() else {
                return;
            };
            let bytes = js_sys::Uint8Array::new(&buffer).to_vec();
            let changed = app.borrow_mut().model.receive(&bytes, now_ms());
            update(&app, changed);
        });
    }
    {
        let app = app.clone();
        let s = socket.clone();
        on::<web_sys::CloseEvent>(&socket, "close", move |_| {
            let current = app.borrow().socket.as_ref().is_some_and(|c| c == &s);
            if current {
                app.borrow_mut().model.link = LinkState::Closed;
                show_link(&app.borrow().model);
                schedule_reconnect(&app);
            }
        });
    }
    let mut a = app.borrow_mut();
    a.model.link = LinkState::Connecting;
    a.socket = Some(socket);
    show_link(&a.model);
}

fn schedule_reconnect(app: &Rc<RefCell<App>>) {
    let delay = {
        let mut a = app.borrow_mut();
        let d = a.reconnect_delay_ms;
        a.reconnect_delay_ms = (d * 2).min(10_000);
        d
    };
    let app = app.clone();
    // The session may have ended while the link was down: ask again before linking.
    let f = Closure::once_into_js(move || {
        if app.borrow().model.link == LinkState::Closed {
            load_link_info(&app);
        }
    });
    if let Some(w) = web_sys::window() {
        let _ = w.set_timeout_with_callback_and_timeout_and_arguments_0(f.unchecked_ref(), delay);
    }
}

fn send(app: &Rc<RefCell<App>>, key: RequestKey, payload: Vec<u8>) {
    let a = app.borrow();
    if a.model.role.is_some() && !a.model.may(key) {
        let role = a.model.role.map_or("", Role::name);
        set_text("request-status", &format!("not sent: a {role} may not do that"));
        return;
    }
    let Some(frame) = a.model.request_frame(key, payload) else {
        set_text("request-status", "not linked to an agent yet");
        return;
    };
    match &a.socket {
        Some(s) if s.ready_state() == WebSocket::OPEN && s.buffered_amount() < MAX_BUFFERED => {
            let _ = s.send_with_u8_array(&frame);
        }
        _ => set_text("request-status", "not sent: the link is down"),
    }
}

fn request(app: &Rc<RefCell<App>>, key: RequestKey, body: RequestBody) {
    let id = app.borrow_mut().model.next_request_id();
    set_text("request-status", "sent…");
    send(app, key, Request { id, body }.encode());
}

/// A change to the open recording's labels; the agent signs it with its user.
fn label(
    app: &Rc<RefCell<App>>,
    name: String,
    task: Option<String>,
    mark: Vec<u64>,
    unmark: Vec<u64>,
    verdict: Option<Verdict>,
) {
    let body = RequestBody::Label {
        name,
        task,
        mark,
        unmark,
        verdict,
        by: None,
    };
    request(app, RequestKey::Label, body);
}

fn open_name(app: &Rc<RefCell<App>>) -> Option<String> {
    app.borrow().model.wanted_recording.clone()
}

fn wire_controls(app: &Rc<RefCell<App>>) {
    {
        let app = app.clone();
        on_id::<web_sys::Event>("colour-mode", "change", move |e| {
            let Some(s) = e.target().and_then(|t| t.dyn_into::<HtmlSelectElement>().ok()) else {
                return;
            };
            if let Some(mode) = ColourMode::parse(&s.value()) {
                let mut a = app.borrow_mut();
                a.colour = mode;
                a.cloud_dirty = true;
                drop(a);
                show_legend(mode);
            }
        });
    }
    {
        let app = app.clone();
        on_id::<web_sys::Event>("reconnect", "click", move |_| {
            let old = app.borrow_mut().socket.take();
            if let Some(s) = old {
                let _ = s.close();
            }
            app.borrow_mut().reconnect_delay_ms = 500;
            load_link_info(&app);
        });
    }
    for (id, key, action) in [
        ("stop", RequestKey::Stop, CommandAction::Stop),
        ("pause", RequestKey::Run, CommandAction::Pause),
        ("resume", RequestKey::Run, CommandAction::Resume),
    ] {
        let app = app.clone();
        on_id::<web_sys::Event>(id, "click", move |_| {
            let id = app.borrow_mut().model.next_request_id();
            send(&app, key, Command { id, action }.encode());
        });
    }
    {
        let app = app.clone();
        on_id::<web_sys::Event>("list-recordings", "click", move |_| {
            request(&app, RequestKey::Browse, RequestBody::ListRecordings);
        });
    }
    {
        let app = app.clone();
        on_id::<web_sys::MouseEvent>("recordings", "click", move |e| {
            let name = e
                .target()
                .and_then(|t| t.dyn_into::<Element>().ok())
                .and_then(|t| t.closest("[data-recording]").ok().flatten())
                .and_then(|t| t.get_attribute("data-recording"));
            if let Some(name) = name {
                {
                    let mut a = app.borrow_mut();
                    a.frame_index = 0;
                    a.model.wanted_recording = Some(name.clone());
                    a.frame_in_flight = true;
                    a.frame_pending = None;
                }
                request(
                    &app,
                    RequestKey::Browse,
                    RequestBody::OpenRecording { name: name.clone() },
                );
                request(&app, RequestKey::Browse, RequestBody::Frame { name, index: 0 });
            }
        });
    }
    {
        let app = app.clone();
        on_id::<web_sys::Event>("frame-slider", "input", move |e| {
            let Some(i) = e.target().and_then(|t| t.dyn_into::<HtmlInputElement>().ok()) else {
                return;
            };
            let index: u32 = i.value().parse().unwrap_or(0);
            let send_now = {
                let mut a = app.borrow_mut();
                a.frame_index = index;
                if a.frame_in_flight {
                    a.frame_pending = Some(index);
                    false
                } else {
                    a.frame_in_flight = true;
                    true
                }
            };
            if let (true, Some(name)) = (send_now, open_name(&app)) {
                request(&app, RequestKey::Browse, RequestBody::Frame { name, index });
            }
            show_recording(&app.borrow());
        });
    }
    {
        let app = app.clone();
        on_id::<web_sys::Event>("mark-keyframe", "click", move |_| {
            let (name, stamp, marked) = {
                let a = app.borrow();
                let Some(r) = a.model.recording.as_ref() else {
                    return;
                };
                let Some(&stamp) = r.frame_stamps.get(a.frame_index as usize) else {
                    return;
                };
                (r.name.clone(), stamp, r.keyframes.contains(&stamp))
            };
            let (mark, unmark) = if marked {
                (vec![], vec![stamp])
            } else {
                (vec![stamp], vec![])
            };
            label(&app, name, None, mark, unmark, None);
        });
    }
    {
        let app = app.clone();
        on_id::<web_sys::Event>("save-task", "click", move |_| {
            let task = el("task-name")
                .and_then(|e| e.dyn_into::<HtmlInputElement>().ok())
                .map(|i| i.value().trim().to_owned())
                .unwrap_or_default();
            if let (Some(name), false) = (open_name(&app), task.is_empty()) {
                label(&app, name, Some(task), vec![], vec![], None);
            }
        });
    }
    for (id, verdict) in [("accept", Verdict::Accepted), ("reject", Verdict::Rejected)] {
        let app = app.clone();
        on_id::<web_sys::Event>(id, "click", move |_| {
            if let Some(name) = open_name(&app) {
                label(&app, name, None, vec![], vec![], Some(verdict));
            }
        });
    }
    if let Some(canvas) = el("view") {
        {
            let app = app.clone();
            on::<web_sys::MouseEvent>(&canvas, "mousedown", move |e| {
                app.borrow_mut().drag = Some((e.client_x(), e.client_y(), e.button() != 0 || e.shift_key()));
            });
        }
        {
            let app = app.clone();
            on::<web_sys::MouseEvent>(&document(), "mouseup", move |_| app.borrow_mut().drag = None);
        }
        {
            let app = app.clone();
            on::<web_sys::MouseEvent>(&document(), "mousemove", move |e| {
                let mut a = app.borrow_mut();
                let Some((x, y, pan)) = a.drag else { return };
                let (dx, dy) = ((e.client_x() - x) as f32, (e.client_y() - y) as f32);
                a.drag = Some((e.client_x(), e.client_y(), pan));
                if let Some(v) = a.view.as_mut() {
                    if pan {
                        v.orbit.pan(dx, dy);
                    } else {
                        v.orbit.rotate(dx, dy);
                    }
                }
            });
        }
        {
            let app = app.clone();
            on::<web_sys::WheelEvent>(&canvas, "wheel", move |e| {
                e.prevent_default();
                if let Some(v) = app.borrow_mut().view.as_mut() {
                    v.orbit.zoom(e.delta_y() as f32);
                }
            });
        }
        on::<web_sys::MouseEvent>(&canvas, "contextmenu", |e| e.prevent_default());
    }
}

fn show_legend(mode: ColourMode) {
    let text = match mode {
        ColourMode::Rgb => "colour: the camera's RGB",
        ColourMode::MrpAttention => {
            "colour: MRP stream attention, dark blue (none) to yellow (the stream's most)"
        }
        ColourMode::ActionAttention => {
            "colour: action stream attention, dark blue (none) to yellow (the stream's most)"
        }
    };
    set_text("legend", text);
    if let Some(e) = el("legend-ramp") {
        let _ = e.set_attribute(
            "data-visible",
            if mode == ColourMode::Rgb { "false" } else { "true" },
        );
    }
}

/// The requestAnimationFrame callback, which schedules itself again.
type FrameCallback = Closure<dyn FnMut()>;

fn animate(app: Rc<RefCell<App>>) {
    let f: Rc<RefCell<Option<FrameCallback>>> = Rc::new(RefCell::new(None));
    let g = f.clone();
    *g.borrow_mut() = Some(Closure::new(move || {
        frame(&app);
        if let (Some(w), Some(cb)) = (web_sys::window(), f.borrow().as_ref()) {
            let _ = w.request_animation_frame(cb.as_ref().unchecked_ref());
        }
    }));
    if let (Some(w), Some(cb)) = (web_sys::window(), g.borrow().as_ref()) {
        let _ = w.request_animation_frame(cb.as_ref().unchecked_ref());
    }
}

fn frame(app: &Rc<RefCell<App>>) {
    let mut a = app.borrow_mut();
    let a = &mut *a;
    if a.cloud_dirty {
        a.cloud_dirty = false;
        // An open recording's frame takes the view while it is being labelled.
        let shown = a
            .model
            .recording_frame
            .as_ref()
            .filter(|_| a.model.recording.is_some())
            .or(a.model.live.as_ref());
        if let (Some(f), Some(v)) = (shown, a.view.as_mut()) {
            let (mut p, mut c) = vertices(f, a.colour);
            let (mp, mc) = markers(f);
            p.extend_from_slice(&mp);
            c.extend_from_slice(&mc);
            v.upload(&p, &c);
            if !a.fitted && !f.is_empty() {
                a.fitted = true;
                let extent = (0..3).map(|i| f.max[i] - f.min[i]).fold(0.0f32, f32::max);
                v.orbit.target = std::array::from_fn(|i| (f.min[i] + f.max[i]) / 2.0);
                v.orbit.distance = (extent * 1.3).clamp(0.5, 10.0);
            }
            let t = perf_ms();
            a.draws.push_back(t);
            while a.draws.front().is_some_and(|&d| t - d > 2000.0) {
                a.draws.pop_front();
            }
            let fps = a.draws.len() as f64 / 2.0;
            set_text("draw-rate", &format!("{fps:.1}"));
        }
    }
    if let Some(v) = a.view.as_ref() {
        v.draw();
    }
}

fn update(app: &Rc<RefCell<App>>, changed: Changed) {
    let mut a = app.borrow_mut();
    match changed {
        Changed::Nothing => {}
        Changed::Live | Changed::RecordingFrame => {
            a.cloud_dirty = true;
            if let Some(f) = &a.model.live {
                set_text("point-count", &f.len().to_string());
                set_text("frames-received", &a.model.frames_received.to_string());
                if let Some(l) = a.model.last_latency_ms {
                    set_text("latency", &format!("{l:.0} ms"));
                }
            }
            if changed == Changed::RecordingFrame {
                a.frame_in_flight = false;
                let pending = a.frame_pending.take();
                drop(a);
                show_thumbnail(&app.borrow());
                if let (Some(index), Some(name)) = (pending, open_name(app)) {
                    app.borrow_mut().frame_in_flight = true;
                    request(app, RequestKey::Browse, RequestBody::Frame { name, index });
                }
            }
        }
        Changed::Status => {
            if let Some(s) = &a.model.status {
                set_text(
                    "agent",
                    &format!(
                        "{} ({}, agent {}): {}{}",
                        s.robot,
                        s.robot_kind,
                        s.agent_version,
                        s.activity,
                        if s.stopped {
                            ", stopped"
                        } else if s.paused {
                            ", paused"
                        } else {
                            ""
                        }
                    ),
                );
            }
        }
        Changed::Modules => show_modules(&a.model),
        Changed::Training => show_training(&a.model),
        Changed::Episode => {
            if let Some(e) = &a.model.episode {
                set_text(
                    "episode",
                    &format!(
                        "episode {} · task {} · setting {} · step {}/{} · completion {:.2}{}",
                        e.episode,
                        e.task_guess.as_deref().unwrap_or("unknown"),
                        e.setting.as_deref().unwrap_or("-"),
                        e.step,
                        e.max_steps,
                        e.completion,
                        match (e.score, &e.end) {
                            (Some(s), Some(end)) => format!(" · ended ({end}), score {s:.2}"),
                            _ => String::new(),
                        }
                    ),
                );
            }
        }
        Changed::Recordings => show_recordings(&a.model),
        Changed::Recording => {
            a.cloud_dirty = true;
            let frames = a
                .model
                .recording
                .as_ref()
                .map(|r| r.frame_stamps.len())
                .unwrap_or(0);
            if a.frame_index as usize >= frames {
                a.frame_index = 0;
            }
            show_recording(&a);
        }
        Changed::Reply => {
            // A refused frame request must not leave the slider waiting for ever.
            if a.model.last_reply.as_ref().is_some_and(|r| r.error.is_some()) {
                a.frame_in_flight = false;
            }
            let text = match (&a.model.last_reply, a.model.problems.back()) {
                (Some(r), _) if r.error.is_none() => format!("request {} done", r.id),
                (_, Some(p)) => p.clone(),
                _ => String::new(),
            };
            set_text("request-status", &text);
        }
    }
}

fn bar(value: Option<f32>, max: f32) -> String {
    let w = value.map(|v| (v / max).clamp(0.0, 1.0) * 100.0).unwrap_or(0.0);
    format!("<span class=\"bar\"><span style=\"width:{w:.0}%\"></span></span>")
}

fn show_modules(model: &Model) {
    let Some(m) = &model.modules else { return };
    set_text("active-module", model.active_module().unwrap_or("none yet"));
    let mut html = format!(
        "<tr><th>module</th><th>state</th><th>score</th><th>uncertainty</th><th>buffer</th></tr><caption>{} · {} timesteps</caption>",
        escape(&m.method),
        m.timesteps
    );
    for module in &m.modules {
        html.push_str(&format!(
            "<tr class=\"{}\" data-module=\"{}\"><td>{}</td><td>{}{}</td><td>{} {}</td><td>{} {}</td><td>{} frames</td></tr>",
            if module.active { "active" } else { "" },
            module.index,
            escape(&module.name),
            if module.active { "active, " } else { "" },
            if module.frozen { "frozen" } else { "learning" },
            bar(module.score, 3.4),
            module.score.map(|s| format!("{s:.2}")).unwrap_or_else(|| "-".into()),
            bar(module.uncertainty, 1.0),
            module.uncertainty.map(|s| format!("{s:.2}")).unwrap_or_else(|| "-".into()),
            module.buffer_frames
        ));
    }
    set_html("modules", &html);
}

fn show_training(model: &Model) {
    let Some(last) = model.training.back() else { return };
    set_text(
        "training",
        &format!(
            "task {}/{} {} · {} timesteps · module {} · policy loss {} · critic loss {}",
            last.task_index + 1,
            last.tasks,
            last.task.as_deref().unwrap_or(""),
            last.timesteps,
            last.module,
            last.policy_loss
                .map(|l| format!("{l:.3}"))
                .unwrap_or_else(|| "frozen".into()),
            last.critic_loss
                .map(|l| format!("{l:.3}"))
                .unwrap_or_else(|| "-".into()),
        ),
    );
    let Some(canvas) = el("loss-chart").and_then(|c| c.dyn_into::<HtmlCanvasElement>().ok()) else {
        return;
    };
    let Some(ctx) = canvas
        .get_context("2d")
        .ok()
        .flatten()
        .and_then(|c| c.dyn_into::<web_sys::CanvasRenderingContext2d>().ok())
    else {
        return;
    };
    let (w, h) = (f64::from(canvas.width()), f64::from(canvas.height()));
    ctx.clear_rect(0.0, 0.0, w, h);
    let series: [(&str, Vec<f32>); 2] = [
        (
            "#4cc9f0",
            model.training.iter().filter_map(|t| t.policy_loss).collect(),
        ),
        (
            "#f72585",
            model.training.iter().filter_map(|t| t.critic_loss).collect(),
        ),
    ];
    let max = series
        .iter()
        .flat_map(|(_, s)| s.iter().copied())
        .filter(|v| v.is_finite())
        .fold(1e-6f32, f32::max);
    for (colour, s) in &series {
        if s.len() < 2 {
            continue;
        }
        ctx.set_stroke_style_str(colour);
        ctx.begin_path();
        for (i, v) in s.iter().enumerate() {
            let x = i as f64 / (s.len() - 1) as f64 * w;
            let y = h - f64::from(v.clamp(0.0, max) / max) * (h - 4.0) - 2.0;
            if i == 0 {
                ctx.move_to(x, y);
            } else {
                ctx.line_to(x, y);
            }
        }
        ctx.stroke();
    }
    set_text("loss-scale", &format!("0 to {max:.3}"));
}

fn show_recordings(model: &Model) {
    let Some(list) = &model.recordings else { return };
    let mut html = String::new();
    for r in &list.recordings {
        html.push_str(&format!(
            "<li><button data-recording=\"{0}\">{0}</button> {1} · {2} frames · {3} keyframes · {4:?}</li>",
            escape(&r.name),
            escape(r.task.as_deref().unwrap_or("unnamed task")),
            r.frames,
            r.keyframes,
            r.verdict
        ));
    }
    if list.recordings.is_empty() {
        html.push_str("<li>no recordings</li>");
    }
    set_html("recordings", &html);
    let options: String = list
        .tasks
        .iter()
        .map(|t| format!("<option value=\"{}\">", escape(t)))
        .collect();
    set_html("task-names", &options);
}

fn show_recording(a: &App) {
    let Some(r) = &a.model.recording else { return };
    set_text("recording-name", &r.name);
    if let Some(s) = el("frame-slider").and_then(|e| e.dyn_into::<HtmlInputElement>().ok()) {
        s.set_max(&r.frame_stamps.len().saturating_sub(1).to_string());
        s.set_value(&a.frame_index.to_string());
    }
    let stamp = r.frame_stamps.get(a.frame_index as usize).copied();
    let marked = stamp.is_some_and(|s| r.keyframes.contains(&s));
    set_text(
        "frame-info",
        &format!(
            "frame {} of {} · stamp {} ns{}",
            a.frame_index + 1,
            r.frame_stamps.len(),
            stamp.unwrap_or(0),
            if marked { " · keyframe" } else { "" }
        ),
    );
    set_text(
        "mark-keyframe",
        if marked {
            "Unmark keyframe"
        } else {
            "Mark keyframe"
        },
    );
    let keyframes: Vec<String> = r
        .keyframes
        .iter()
        .map(|k| match r.frame_stamps.iter().position(|s| s == k) {
            Some(i) => format!("<li>frame {} ({k} ns)</li>", i + 1),
            None => format!("<li>{k} ns</li>"),
        })
        .collect();
    set_html("keyframes", &keyframes.concat());
    set_text("recording-task", r.task.as_deref().unwrap_or("unnamed"));
    set_text("recording-verdict", &format!("{:?}", r.verdict).to_lowercase());
    if let (Some(input), Some(task)) = (
        el("task-name").and_then(|e| e.dyn_into::<HtmlInputElement>().ok()),
        &r.task,
    ) && input.value().is_empty()
    {
        input.set_value(task);
    }
    let history: String = r
        .history
        .iter()
        .rev()
        .take(8)
        .map(|h| {
            format!(
                "<li>{} · {} · {}</li>",
                escape(&h.at),
                escape(&h.by),
                escape(&h.what)
            )
        })
        .collect();
    set_html("labels-history", &history);
}

fn show_thumbnail(a: &App) {
    let Some(t) = a
        .model
        .recording_frame
        .as_ref()
        .and_then(|f| f.thumbnail.as_ref())
    else {
        return;
    };
    let Some(canvas) = el("thumbnail").and_then(|c| c.dyn_into::<HtmlCanvasElement>().ok()) else {
        return;
    };
    canvas.set_width(u32::from(t.width));
    canvas.set_height(u32::from(t.height));
    let mut rgba = Vec::with_capacity(t.rgb.len() / 3 * 4);
    for p in t.rgb.chunks_exact(3) {
        rgba.extend_from_slice(&[p[0], p[1], p[2], 255]);
    }
    let Ok(image) = web_sys::ImageData::new_with_u8_clamped_array_and_sh(
        wasm_bindgen::Clamped(&rgba),
        u32::from(t.width),
        u32::from(t.height),
    ) else {
        return;
    };
    if let Some(ctx) = canvas
        .get_context("2d")
        .ok()
        .flatten()
        .and_then(|c| c.dyn_into::<web_sys::CanvasRenderingContext2d>().ok())
    {
        let _ = ctx.put_image_data(&image, 0.0, 0.0);
    }
    if let Some(f) = &a.model.recording_frame {
        set_text("recording-points", &f.len().to_string());
    }
}
