//! Signing in on the page: the sessions the front hands out after a login, and the guard
//! against guessing passwords.
//!
//! A session is a 32-byte random token in a cookie (`HttpOnly; Secure; SameSite=Strict`), held
//! in memory only: a restarted agent asks everyone to sign in again. The table keys on the
//! token's SHA-256, so the tokens themselves are never kept. A session lasts
//! [`SESSION_LIFETIME`] and ends early when its user is removed or given a new password or
//! role (the users file is read again when it changes).

use super::users::{User, Users, UsersError, verify_password};
use saner_shared::wire::access::Role;
use std::collections::HashMap;
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant, SystemTime};

/// The cookie's name. `__Host-`: the browser keeps it only if it came over TLS for this host
/// and path `/`, so another service on the same host name cannot plant one.
pub const COOKIE: &str = "__Host-saner_session";
pub const SESSION_LIFETIME: Duration = Duration::from_secs(12 * 3600);
/// Sessions held at once; the oldest goes first.
const MAX_SESSIONS: usize = 1024;
/// Live sessions one user may hold; signing in once more ends their oldest. A leaked password
/// signing in again and again then cannot fill the table and end everyone else's sessions,
/// and a supervisor with a few browsers is never locked out.
pub const MAX_SESSIONS_PER_USER: usize = 16;
/// Failed logins from one address before it must wait.
const FAILURES_ALLOWED: u32 = 5;
const FAILURE_WINDOW: Duration = Duration::from_secs(60);
/// An argon2 check takes about 19 MiB and tens of milliseconds: a burst of logins must not
/// take the robot's computer with it.
const CONCURRENT_CHECKS: usize = 2;

/// URL-safe base64 without padding.
pub fn base64url(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let n = chunk
            .iter()
            .enumerate()
            .fold(0u32, |n, (i, &b)| n | (u32::from(b) << (16 - 8 * i)));
        for i in 0..=chunk.len() {
            out.push(ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char);
        }
    }
    out
}

/// Who a session belongs to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Signed {
    pub user: String,
    pub role: Role,
}

#[derive(Debug)]
struct Session {
    user: String,
    /// The user's hash when signing in: a new password or role ends the session.
    hash: String,
    role: Role,
    expires: Instant,
    created: Instant,
}

/// What login attempts are counted against: the address they come from, and the name they
/// try (so guessing one account from many addresses waits too).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Attempts {
    Address(IpAddr),
    Name(String),
}

#[derive(Debug, Default)]
struct Failures {
    count: u32,
    since: Option<Instant>,
}

/// What identifies one version of the users file: a rewrite renames a new inode into place,
/// so two saves within one timestamp tick still differ.
type FileStamp = Option<(SystemTime, u64, u64)>;

fn file_stamp(path: &std::path::Path) -> FileStamp {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len(), m.ino()))
}

#[derive(Debug)]
struct UsersCache {
    users: Users,
    stamp: FileStamp,
}

/// Why a login did not succeed.
#[derive(Debug, thiserror::Error)]
pub enum LoginError {
    #[error("wrong name or password")]
    Wrong,
    #[error("too many failed logins from this address: try again in {0} s")]
    Throttled(u64),
    #[error(transparent)]
    Users(#[from] UsersError),
}

/// The front's sign-in state.
#[derive(Debug)]
pub struct Sessions {
    users_path: PathBuf,
    users: Mutex<UsersCache>,
    sessions: Mutex<HashMap<[u8; 32], Session>>,
    failures: Mutex<HashMap<Attempts, Failures>>,
    checks: tokio::sync::Semaphore,
    /// A hash of a random password, checked for names that are not users.
    decoy_hash: String,
}

fn digest(token: &str) -> [u8; 32] {
    let d = ring::digest::digest(&ring::digest::SHA256, token.as_bytes());
    let mut out = [0u8; 32];
    out.copy_from_slice(d.as_ref());
    out
}

impl Sessions {
    /// Sessions for the users in `users_path`, which must exist and name at least one user.
    pub fn open(users_path: PathBuf) -> Result<Self, UsersError> {
        let stamp = file_stamp(&users_path);
        let users = Users::load(&users_path)?;
        Ok(Self {
            users_path,
            users: Mutex::new(UsersCache { users, stamp }),
            sessions: Mutex::new(HashMap::new()),
            failures: Mutex::new(HashMap::new()),
            checks: tokio::sync::Semaphore::new(CONCURRENT_CHECKS),
            decoy_hash: super::users::hash_password(&super::users::generate_password()?)?,
        })
    }

    pub fn user_count(&self) -> usize {
        self.users.lock().map(|u| u.users.users.len()).unwrap_or_default()
    }

    /// The user as the file says now: re-read when it changed, kept as it was when the new
    /// file cannot be read (with a warning), so a bad edit does not lock everyone out.
    fn current_user(&self, name: &str) -> Option<User> {
        let mut cache = self.users.lock().ok()?;
        let stamp = file_stamp(&self.users_path);
        if stamp != cache.stamp {
            match Users::load(&self.users_path) {
                Ok(users) => {
                    tracing::info!(path = %self.users_path.display(), "users file changed: read again");
                    cache.users = users;
                    cache.stamp = stamp;
                }
                // Read again next time: a file caught half-edited is whole a moment later.
                Err(e) => tracing::warn!("{e}; keeping the users read before"),
            }
        }
        cache.users.get(name).cloned()
    }

    /// Count an attempt against the address and the name before checking it, so attempts
    /// sent at once are counted at once; `Err(seconds to wait)` when either is used up.
    fn reserve(&self, peer: IpAddr, name: &str) -> Result<(), u64> {
        let Ok(mut failures) = self.failures.lock() else {
            return Err(FAILURE_WINDOW.as_secs());
        };
        if failures.len() > 4096 {
            failures.retain(|_, f| f.since.is_some_and(|s| s.elapsed() < FAILURE_WINDOW));
        }
        let keys = [
            Attempts::Address(peer),
            Attempts::Name(name.chars().take(64).collect()),
        ];
        for key in &keys {
            let f = failures.entry(key.clone()).or_default();
            if f.since.is_none_or(|s| s.elapsed() >= FAILURE_WINDOW) {
                *f = Failures {
                    count: 0,
                    since: Some(Instant::now()),
                };
            }
            if f.count >= FAILURES_ALLOWED {
                let left = f
                    .since
                    .map_or(FAILURE_WINDOW, |s| FAILURE_WINDOW.saturating_sub(s.elapsed()));
                return Err(left.as_secs().max(1));
            }
        }
        for key in keys {
            failures.entry(key).or_default().count += 1;
        }
        Ok(())
    }

    /// A reserved attempt that succeeded does not count as a failure; earlier failures stand.
    fn release(&self, peer: IpAddr, name: &str) {
        if let Ok(mut failures) = self.failures.lock() {
            for key in [
                Attempts::Address(peer),
                Attempts::Name(name.chars().take(64).collect()),
            ] {
                if let Some(f) = failures.get_mut(&key) {
                    f.count = f.count.saturating_sub(1);
                }
            }
        }
    }

    /// Check a name and password; on success a new session's token for the cookie.
    pub async fn login(
        &self,
        peer: IpAddr,
        name: &str,
        password: &str,
    ) -> Result<(String, Signed), LoginError> {
        self.reserve(peer, name).map_err(LoginError::Throttled)?;
        let user = self.current_user(name);
        // An unknown name costs the same check as a wrong password, so timing does not tell
        // which names exist.
        let hash = user
            .as_ref()
            .map_or_else(|| self.decoy_hash.clone(), |u| u.hash.clone());
        let password = password.to_owned();
        let ok = {
            let _permit = self.checks.acquire().await.map_err(|_| LoginError::Wrong)?;
            tokio::task::spawn_blocking(move || verify_password(&password, &hash))
                .await
                .unwrap_or(false)
        };
        let Some(user) = user.filter(|_| ok) else {
            return Err(LoginError::Wrong);
        };
        self.release(peer, name);
        let mut raw = [0u8; 32];
        ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut raw)
            .map_err(|_| LoginError::Wrong)?;
        let token = base64url(&raw);
        let now = Instant::now();
        if let Ok(mut sessions) = self.sessions.lock() {
            sessions.retain(|_, s| s.expires > now);
            let held = sessions.values().filter(|s| s.user == user.name).count();
            if held >= MAX_SESSIONS_PER_USER
                && let Some(oldest) = sessions
                    .iter()
                    .filter(|(_, s)| s.user == user.name)
                    .min_by_key(|(_, s)| s.created)
                    .map(|(k, _)| *k)
            {
                sessions.remove(&oldest);
            }
            if sessions.len() >= MAX_SESSIONS
                && let Some(oldest) = sessions.iter().min_by_key(|(_, s)| s.created).map(|(k, _)| *k)
            {
                sessions.remove(&oldest);
            }
            sessions.insert(
                digest(&token),
                Session {
                    user: user.name.clone(),
                    hash: user.hash.clone(),
                    role: user.role,
                    expires: now + SESSION_LIFETIME,
                    created: now,
                },
            );
        }
        Ok((
            token,
            Signed {
                user: user.name,
                role: user.role,
            },
        ))
    }

    /// Who holds `token`, if it is a live session of a user who is still as they were.
    pub fn check(&self, token: &str) -> Option<Signed> {
        let key = digest(token);
        let (user, hash, role) = {
            let sessions = self.sessions.lock().ok()?;
            let s = sessions.get(&key)?;
            if s.expires <= Instant::now() {
                return None;
            }
            (s.user.clone(), s.hash.clone(), s.role)
        };
        match self.current_user(&user) {
            Some(u) if u.hash == hash && u.role == role => Some(Signed { user, role }),
            _ => {
                if let Ok(mut sessions) = self.sessions.lock() {
                    sessions.remove(&key);
                }
                None
            }
        }
    }

    pub fn logout(&self, token: &str) {
        if let Ok(mut sessions) = self.sessions.lock() {
            sessions.remove(&digest(token));
        }
    }
}

/// The session token in a `Cookie` header, if any.
pub fn session_cookie(header: Option<&str>) -> Option<&str> {
    header?
        .split(';')
        .filter_map(|c| c.trim().split_once('='))
        .find(|(name, _)| *name == COOKIE)
        .map(|(_, v)| v)
        .filter(|v| !v.is_empty())
}

/// The `Set-Cookie` value that hands out `token`.
pub fn set_cookie(token: &str) -> String {
    format!(
        "{COOKIE}={token}; Path=/; Max-Age={}; HttpOnly; Secure; SameSite=Strict",
        SESSION_LIFETIME.as_secs()
    )
}

/// The `Set-Cookie` value that ends the session in the browser.
pub fn clear_cookie() -> String {
    format!("{COOKIE}=; Path=/; Max-Age=0; HttpOnly; Secure; SameSite=Strict")
}

/// The fields of an `application/x-www-form-urlencoded` body.
pub fn form_fields(body: &[u8]) -> Option<HashMap<String, String>> {
    let text = std::str::from_utf8(body).ok()?;
    let mut fields = HashMap::new();
    for pair in text.split('&').filter(|p| !p.is_empty()) {
        let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
        fields.insert(url_decode(k)?, url_decode(v)?);
    }
    Some(fields)
}

fn url_decode(s: &str) -> Option<String> {
    let mut out = Vec::with_capacity(s.len());
    let mut bytes = s.bytes();
    while let Some(b) = bytes.next() {
        match b {
            b'+' => out.push(b' '),
            b'%' => {
                let hi = (bytes.next()? as char).to_digit(16)?;
                let lo = (bytes.next()? as char).to_digit(16)?;
                out.push((hi * 16 + lo) as u8);
            }
            b => out.push(b),
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64url_matches_the_rfc_vectors() {
        // RFC 4648 §10, in the URL-safe alphabet without padding.
        for (input, expected) in [
            ("", ""),
            ("f", "Zg"),
            ("fo", "Zm8"),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg"),
            ("fooba", "Zm9vYmE"),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64url(input.as_bytes()), expected);
        }
        assert_eq!(base64url(&[0xfb, 0xff]), "-_8");
    }

    #[test]
    fn cookies_and_forms_parse() {
        assert_eq!(
            session_cookie(Some("a=1; __Host-saner_session=tok; b=2")),
            Some("tok")
        );
        assert_eq!(session_cookie(Some("saner_session=tok")), None);
        assert_eq!(session_cookie(Some("__Host-saner_sessionx=tok")), None);
        assert_eq!(session_cookie(Some("__Host-saner_session=")), None);
        assert_eq!(session_cookie(None), None);
        let c = set_cookie("abc");
        for attribute in ["HttpOnly", "Secure", "SameSite=Strict", "Path=/"] {
            assert!(c.contains(attribute), "{c}");
        }
        let f = form_fields(b"name=ada&password=a+b%26c%3D%F0%9F%A4%96").expect("parses");
        assert_eq!(f["name"], "ada");
        assert_eq!(f["password"], "a b&c=🤖");
        assert!(form_fields(b"a=%zz").is_none());
        assert!(form_fields(b"a=%f0").is_none());
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_user_holds_a_bounded_number_of_sessions_and_the_oldest_ends_first() {
        let dir = crate::store::tests::tempdir();
        let path = dir.join("users.json");
        let mut users = Users::default();
        for name in ["ada", "bo"] {
            users
                .add(name, Role::Viewer, "a long enough secret", false)
                .expect("add");
        }
        users.save(&path).expect("save");
        let sessions = Sessions::open(path).expect("opens");
        let peer: IpAddr = "127.0.0.9".parse().expect("ip");
        let login = |name: &'static str| {
            let sessions = &sessions;
            async move {
                sessions
                    .login(peer, name, "a long enough secret")
                    .await
                    .expect("signs in")
                    .0
            }
        };
        let bo = login("bo").await;
        let mut ada = Vec::new();
        for _ in 0..MAX_SESSIONS_PER_USER {
            ada.push(login("ada").await);
        }
        assert!(ada.iter().all(|t| sessions.check(t).is_some()));
        let newest = login("ada").await;
        assert!(sessions.check(&newest).is_some());
        assert_eq!(sessions.check(&ada[0]), None, "the oldest of ada's sessions ends");
        assert!(ada[1..].iter().all(|t| sessions.check(t).is_some()));
        assert!(
            sessions.check(&bo).is_some(),
            "another user's session is untouched"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn logins_make_sessions_that_end_with_the_user() {
        let dir = crate::store::tests::tempdir();
        let path = dir.join("users.json");
        let mut users = Users::default();
        users
            .add("ada", Role::Labeler, "a long enough secret", false)
            .expect("add");
        users.save(&path).expect("save");
        let sessions = Sessions::open(path.clone()).expect("opens");
        let peer: IpAddr = "127.0.0.9".parse().expect("ip");
        assert!(matches!(
            sessions.login(peer, "ada", "wrong password!!").await,
            Err(LoginError::Wrong)
        ));
        assert!(matches!(
            sessions.login(peer, "nobody", "a long enough secret").await,
            Err(LoginError::Wrong)
        ));
        let (token, signed) = sessions
            .login(peer, "ada", "a long enough secret")
            .await
            .expect("signs in");
        assert_eq!(
            signed,
            Signed {
                user: "ada".into(),
                role: Role::Labeler
            }
        );
        assert_eq!(sessions.check(&token), Some(signed));
        assert_eq!(sessions.check("forged"), None);

        // A new role in the file ends the session (saved at once: the inode tells), and so
        // does logging out.
        users
            .add("ada", Role::Operator, "a long enough secret", true)
            .expect("replace");
        users.save(&path).expect("save");
        assert_eq!(sessions.check(&token), None);
        let (token, signed) = sessions
            .login(peer, "ada", "a long enough secret")
            .await
            .expect("signs in again");
        assert_eq!(signed.role, Role::Operator);
        sessions.logout(&token);
        assert_eq!(sessions.check(&token), None);

        // Guessing: after five failures even the right password waits.
        for _ in 0..FAILURES_ALLOWED {
            let _ = sessions.login(peer, "ada", "guess guess guess").await;
        }
        assert!(matches!(
            sessions.login(peer, "ada", "a long enough secret").await,
            Err(LoginError::Throttled(_))
        ));
        // The name is used up too, from any address: guesses from five fresh addresses (those
        // the first address was throttled on were never checked, so never counted).
        for i in 0..FAILURES_ALLOWED {
            let fresh: IpAddr = format!("127.0.1.{i}").parse().expect("ip");
            let _ = sessions.login(fresh, "ada", "guess guess guess").await;
        }
        let other: IpAddr = "127.0.0.10".parse().expect("ip");
        assert!(matches!(
            sessions.login(other, "ada", "a long enough secret").await,
            Err(LoginError::Throttled(_))
        ));
        // Attempts sent at once are counted at once: of twenty, five are checked.
        let third: IpAddr = "127.0.0.11".parse().expect("ip");
        let sessions = std::sync::Arc::new(sessions);
        let attempts: Vec<_> = (0..20)
            .map(|_| {
                let sessions = sessions.clone();
                tokio::spawn(async move { sessions.login(third, "nobody-else", "guess guess guess").await })
            })
            .collect();
        let mut checked = 0;
        for a in attempts {
            if matches!(a.await.expect("joins"), Err(LoginError::Wrong)) {
                checked += 1;
            }
        }
        assert_eq!(checked, FAILURES_ALLOWED);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
