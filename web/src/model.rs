//! What the page knows, updated from the link's samples; no DOM here, so it is tested natively.

use saner_shared::wire::access::{LinkInfo, Role};
use saner_shared::wire::keys::{KeyKind, RequestKey, RobotKeys, Stream};
use saner_shared::wire::messages::{
    AgentStatus, CloudFrame, EpisodeStatus, JsonMessage, ModulesStatus, RecordingDetail, RecordingList,
    Reply, TrainingProgress,
};
use saner_shared::wire::remote_api::{
    ClientFrame, ClientMessage, Encoding, Locality, Qos, Sample, ServerFrame, ServerMessage,
};
use std::collections::VecDeque;

/// How the cloud is coloured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColourMode {
    #[default]
    Rgb,
    MrpAttention,
    ActionAttention,
}

impl ColourMode {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "rgb" => Some(Self::Rgb),
            "mrp-attention" => Some(Self::MrpAttention),
            "action-attention" => Some(Self::ActionAttention),
            _ => None,
        }
    }
}

/// The colour map for attention (0 → dark blue, 1 → yellow, through magenta and orange: a
/// perceptually ordered ramp close to matplotlib's plasma).
pub fn attention_colour(w: u8) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [13.0, 8.0, 135.0],
        [126.0, 3.0, 168.0],
        [204.0, 71.0, 120.0],
        [248.0, 149.0, 64.0],
        [240.0, 249.0, 33.0],
    ];
    let t = f32::from(w) / 255.0 * 4.0;
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    std::array::from_fn(|c| (STOPS[i][c] + (STOPS[i + 1][c] - STOPS[i][c]) * f).round() as u8)
}

/// Vertex data for one frame: positions in metres and colours, for the view.
pub fn vertices(frame: &CloudFrame, mode: ColourMode) -> (Vec<f32>, Vec<u8>) {
    let n = frame.len();
    let mut positions = Vec::with_capacity(n * 3);
    let mut colours = Vec::with_capacity(n * 3);
    let weights = match mode {
        ColourMode::Rgb => None,
        ColourMode::MrpAttention => Some(&frame.mrp_attention),
        ColourMode::ActionAttention => Some(&frame.action_attention),
    };
    for i in 0..n {
        positions.extend_from_slice(&frame.position(i));
        let c = match weights {
            Some(w) if w.len() == n => attention_colour(w[i]),
            // A stream without attention (the single-stream variants' MRP stream): grey.
            Some(_) => [90, 90, 90],
            None => frame.colours[i],
        };
        colours.extend_from_slice(&c);
    }
    (positions, colours)
}

/// The link's state, as the status line shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LinkState {
    #[default]
    Connecting,
    Open,
    /// Closed; a reconnect is due.
    Closed,
}

/// Everything the page shows.
#[derive(Debug, Default)]
pub struct Model {
    pub link: LinkState,
    /// The robot this agent serves, from `/link-info`; nothing is subscribed before it.
    pub keys: Option<RobotKeys>,
    /// Who the page is signed in as (`None` without a login) and what that role may send.
    pub user: Option<String>,
    pub role: Option<Role>,
    pub status: Option<AgentStatus>,
    pub live: Option<CloudFrame>,
    pub recording_frame: Option<CloudFrame>,
    pub modules: Option<ModulesStatus>,
    pub training: VecDeque<TrainingProgress>,
    pub episode: Option<EpisodeStatus>,
    pub recordings: Option<RecordingList>,
    pub recording: Option<RecordingDetail>,
    pub last_reply: Option<Reply>,
    /// Messages the page could not read, with why (the newest few).
    pub problems: VecDeque<String>,
    pub frames_received: u64,
    /// Publish-to-receive latency of the last live frame, ms (agent and page clocks).
    pub last_latency_ms: Option<f64>,
    /// The recording this page opened: details and frames of others (another page's) are
    /// ignored, so labels always go to the recording shown.
    pub wanted_recording: Option<String>,
    next_request: u64,
}

/// What changed, so the page redraws only that.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Changed {
    Nothing,
    Status,
    Live,
    RecordingFrame,
    Modules,
    Training,
    Episode,
    Recordings,
    Recording,
    Reply,
}

/// The most training points the chart keeps.
pub const TRAINING_HISTORY: usize = 2000;

/// The subscriber id the page uses for everything.
pub const SUBSCRIBER: u32 = 1;

impl Model {
    /// What `/link-info` said: the robot to follow and the page's role. `false` when the
    /// robot's name is not one keys can carry.
    pub fn set_link_info(&mut self, info: &LinkInfo) -> bool {
        let Ok(keys) = RobotKeys::new(&info.robot) else {
            self.problem(format!("the agent serves a robot named {:?}", info.robot));
            return false;
        };
        self.keys = Some(keys);
        self.user = info.user.clone();
        self.role = Some(info.role);
        true
    }

    /// Whether the page's role may send requests on `key` (no role yet: no).
    pub fn may(&self, key: RequestKey) -> bool {
        self.role.is_some_and(|r| r.may_publish(key))
    }

    /// The frames to send when the socket opens: a ping and one subscriber on everything of
    /// the robot; none before `/link-info` named it.
    pub fn opening_frames(&self) -> Vec<Vec<u8>> {
        let Some(keys) = &self.keys else {
            return Vec::new();
        };
        vec![
            ClientFrame::new(ClientMessage::Ping).encode(),
            ClientFrame::acked(
                1,
                ClientMessage::DeclareSubscriber {
                    id: SUBSCRIBER,
                    key: keys.all(),
                    origin: Locality::Any,
                },
            )
            .encode(),
        ]
    }

    fn problem(&mut self, p: String) {
        if self.problems.len() >= 8 {
            self.problems.pop_front();
        }
        self.problems.push_back(p);
    }

    /// One frame from the link.
    pub fn receive(&mut self, frame: &[u8], now_unix_ms: f64) -> Changed {
        match ServerFrame::decode(frame) {
            Ok(ServerFrame {
                message: ServerMessage::Sample(s),
                ..
            }) => self.sample(s, now_unix_ms),
            Ok(ServerFrame {
                message: ServerMessage::Error { message },
                ..
            }) => {
                self.problem(format!("the agent refused a request: {message}"));
                Changed::Reply
            }
            Ok(_) => Changed::Nothing,
            Err(e) => {
                self.problem(format!("unreadable frame: {e}"));
                Changed::Nothing
            }
        }
    }

    fn sample(&mut self, s: Sample, now_unix_ms: f64) -> Changed {
        if !s.put {
            return Changed::Nothing;
        }
        let Some(kind) = self.keys.as_ref().and_then(|k| k.classify(&s.key)) else {
            return Changed::Nothing;
        };
        let KeyKind::Stream(stream) = kind else {
            return Changed::Nothing;
        };
        macro_rules! json {
            ($t:ty, $apply:expr, $changed:expr) => {
                match <$t>::decode(&s.payload) {
                    Ok(m) => {
                        #[allow(clippy::redundant_closure_call)]
                        ($apply)(self, m);
                        $changed
                    }
                    Err(e) => {
                        self.problem(format!("{}: {e}", s.key));
                        Changed::Nothing
                    }
                }
            };
        }
        match stream {
            Stream::Cloud | Stream::RecordingFrame => match CloudFrame::decode(&s.payload) {
                Ok(f) if stream == Stream::RecordingFrame && !self.wants(&f) => Changed::Nothing,
                Ok(f) => {
                    if stream == Stream::Cloud {
                        self.frames_received += 1;
                        self.last_latency_ms = Some(now_unix_ms - f.sent_unix_ns as f64 / 1e6);
                        self.live = Some(f);
                        Changed::Live
                    } else {
                        self.recording_frame = Some(f);
                        Changed::RecordingFrame
                    }
                }
                Err(e) => {
                    self.problem(format!("{}: {e}", s.key));
                    Changed::Nothing
                }
            },
            Stream::Status => json!(AgentStatus, |m: &mut Self, v| m.status = Some(v), Changed::Status),
            Stream::Modules => json!(
                ModulesStatus,
                |m: &mut Self, v| m.modules = Some(v),
                Changed::Modules
            ),
            Stream::Training => json!(
                TrainingProgress,
                |m: &mut Self, v| {
                    if m.training.len() >= TRAINING_HISTORY {
                        m.training.pop_front();
                    }
                    m.training.push_back(v);
                },
                Changed::Training
            ),
            Stream::Episode => json!(
                EpisodeStatus,
                |m: &mut Self, v| m.episode = Some(v),
                Changed::Episode
            ),
            Stream::Recordings => json!(
                RecordingList,
                |m: &mut Self, v| m.recordings = Some(v),
                Changed::Recordings
            ),
            Stream::Recording => json!(
                RecordingDetail,
                |m: &mut Self, v| m.recording = Some(v),
                Changed::Recording
            ),
            Stream::Reply => json!(
                Reply,
                |m: &mut Self, v: Reply| {
                    if let Some(e) = &v.error {
                        m.problem(format!("request {}: {e}", v.id));
                    }
                    m.last_reply = Some(v);
                },
                Changed::Reply
            ),
            Stream::Action => Changed::Nothing,
        }
    }

    fn wants(&self, frame: &CloudFrame) -> bool {
        match &frame.source {
            saner_shared::wire::messages::CloudSource::Recording { name, .. } => {
                self.wanted_recording.as_deref() == Some(name.as_str())
            }
            saner_shared::wire::messages::CloudSource::Live => false,
        }
    }

    /// Request ids from `base` on: pages share the reply key, so each starts at a random base.
    pub fn with_request_base(base: u64) -> Self {
        Self {
            next_request: base,
            ..Self::default()
        }
    }

    /// The active module's name, when the agent has said.
    pub fn active_module(&self) -> Option<&str> {
        self.modules
            .as_ref()?
            .modules
            .iter()
            .find(|m| m.active)
            .map(|m| m.name.as_str())
    }

    pub fn next_request_id(&mut self) -> u64 {
        self.next_request += 1;
        self.next_request
    }

    /// A put of `payload` (JSON) on one of the robot's request keys, or `None` before the page
    /// knows which robot it follows. The role is not checked here: the agent does that.
    pub fn request_frame(&self, key: RequestKey, payload: Vec<u8>) -> Option<Vec<u8>> {
        let keys = self.keys.as_ref()?;
        Some(
            ClientFrame::new(ClientMessage::Put {
                key: keys.request(key),
                payload,
                encoding: Encoding::json(),
                attachment: None,
                timestamp: None,
                qos: Qos::default(),
            })
            .encode(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use saner_shared::wire::messages::{CloudMeta, CloudSource, ModuleStatus};
    use saner_shared::wire::remote_api::Sample;

    fn sample(key: &str, payload: Vec<u8>) -> Vec<u8> {
        ServerFrame {
            sequence: None,
            message: ServerMessage::Sample(Sample {
                subscriber: SUBSCRIBER,
                key: key.into(),
                payload,
                put: true,
                encoding: Encoding::bytes(),
                attachment: None,
                timestamp: None,
                qos: Qos::default(),
            }),
        }
        .encode()
        .expect("encodes")
    }

    fn frame() -> CloudFrame {
        let meta = CloudMeta {
            source: CloudSource::Live,
            sequence: 1,
            stamp_ns: 0,
            sent_unix_ns: 1_000_000_000,
            frame_id: "base_link".into(),
            mrp: None,
            target: None,
            gripper: 0.0,
            completion: 0.0,
            thumbnail: None,
        };
        CloudFrame::build(
            meta,
            &[[0.0; 3], [1.0; 3]],
            &[[10, 20, 30], [40, 50, 60]],
            Some(&[0.0, 1.0]),
            None,
        )
        .expect("builds")
    }

    #[test]
    fn samples_update_the_model_of_the_robot_link_info_names() {
        let mut m = Model::default();
        assert!(m.opening_frames().is_empty(), "nothing before /link-info");
        assert_eq!(
            m.receive(&sample("saner/kitchen-1/cloud", frame().encode()), 1_500.0),
            Changed::Nothing,
            "no robot is followed yet"
        );
        assert!(m.set_link_info(&LinkInfo {
            robot: "kitchen-1".into(),
            agent_version: "0.1.0".into(),
            user: Some("ada".into()),
            role: Role::Labeler,
        }));
        assert!(m.may(RequestKey::Label) && !m.may(RequestKey::Stop));
        let opening = m.opening_frames();
        match ClientFrame::decode(&opening[1]).expect("decodes").message {
            ClientMessage::DeclareSubscriber { key, .. } => assert_eq!(key, "saner/kitchen-1/**"),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            m.receive(&sample("saner/kitchen-1/cloud", frame().encode()), 1_500.0),
            Changed::Live
        );
        assert_eq!(m.keys.as_ref().map(RobotKeys::robot), Some("kitchen-1"));
        assert_eq!(m.live.as_ref().map(CloudFrame::len), Some(2));
        assert_eq!(m.last_latency_ms, Some(500.0));
        let modules = ModulesStatus {
            method: "saner".into(),
            timesteps: 40,
            modules: vec![
                ModuleStatus {
                    index: 0,
                    name: "module-0".into(),
                    score: Some(1.0),
                    uncertainty: Some(0.1),
                    lower: Some(0.9),
                    upper: Some(1.1),
                    active: false,
                    frozen: true,
                    buffer_frames: 3,
                },
                ModuleStatus {
                    index: 1,
                    name: "module-1".into(),
                    score: None,
                    uncertainty: None,
                    lower: None,
                    upper: None,
                    active: true,
                    frozen: false,
                    buffer_frames: 0,
                },
            ],
        };
        assert_eq!(
            m.receive(&sample("saner/kitchen-1/modules", modules.encode()), 0.0),
            Changed::Modules
        );
        assert_eq!(m.active_module(), Some("module-1"));
        // Another robot's samples and garbage change nothing.
        assert_eq!(
            m.receive(&sample("saner/other/modules", modules.encode()), 0.0),
            Changed::Nothing
        );
        assert_eq!(
            m.receive(&sample("saner/kitchen-1/modules", b"{".to_vec()), 0.0),
            Changed::Nothing
        );
        assert_eq!(m.receive(&[0xff, 1, 2], 0.0), Changed::Nothing);
        assert_eq!(m.problems.len(), 2);
        let put = m
            .request_frame(RequestKey::Label, b"{}".to_vec())
            .expect("knows the robot");
        match ClientFrame::decode(&put).expect("decodes").message {
            ClientMessage::Put { key, .. } => assert_eq!(key, "saner/kitchen-1/request/label"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn colouring_by_attention_uses_the_ramp() {
        let f = frame();
        let (p, c) = vertices(&f, ColourMode::Rgb);
        assert_eq!(p.len(), 6);
        assert_eq!(&c[..3], &[10, 20, 30]);
        let (_, c) = vertices(&f, ColourMode::MrpAttention);
        assert_eq!(&c[..3], &attention_colour(0));
        assert_eq!(&c[3..], &attention_colour(255));
        let (_, c) = vertices(&f, ColourMode::ActionAttention);
        assert_eq!(&c[..3], &[90, 90, 90]);
        assert_eq!(attention_colour(0), [13, 8, 135]);
        assert_eq!(attention_colour(255), [240, 249, 33]);
    }
}
