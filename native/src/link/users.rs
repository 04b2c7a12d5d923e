//! The supervisors who may sign in to the page: a JSON file the agent manages
//! (`saner users add|list|remove`), one entry per user with a role and an argon2id hash of
//! the password. The file is written whole and readable by its owner only; a file that cannot
//! be read is an error, never replaced.

use crate::store::write_private_atomically;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};
use saner_shared::wire::access::Role;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The format tag in the file, so a later layout can tell this one apart.
pub const FORMAT: &str = "saner-users/1";
/// Shortest password accepted; generated ones are longer.
pub const MIN_PASSWORD: usize = 12;
const MAX_PASSWORD: usize = 1024;

#[derive(Debug, thiserror::Error)]
pub enum UsersError {
    #[error("reading the users file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("the users file {path} is not one Saner wrote ({why}); fix or move it, nothing was changed")]
    Corrupt { path: PathBuf, why: String },
    #[error("writing the users file {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("user name {0:?}: use 1 to 64 of a-z, A-Z, 0-9, '.', '_' and '-'")]
    BadName(String),
    #[error("a password needs {MIN_PASSWORD} to {MAX_PASSWORD} characters")]
    BadPassword,
    #[error("{0} is already a user (give --replace to set a new password or role)")]
    Exists(String),
    #[error("{0} is not a user")]
    Unknown(String),
    #[error("hashing the password: {0}")]
    Hash(String),
}

/// One supervisor.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct User {
    pub name: String,
    pub role: Role,
    /// The argon2id hash in PHC form, salt and parameters included.
    pub hash: String,
    pub added_unix: u64,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct UsersFile {
    format: String,
    users: Vec<User>,
}

/// The users file's contents.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Users {
    pub users: Vec<User>,
}

pub fn check_name(name: &str) -> Result<(), UsersError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b));
    if ok {
        Ok(())
    } else {
        Err(UsersError::BadName(name.to_owned()))
    }
}

/// The argon2id hash of `password`, with a fresh random salt.
pub fn hash_password(password: &str) -> Result<String, UsersError> {
    if password.chars().count() < MIN_PASSWORD || password.len() > MAX_PASSWORD {
        return Err(UsersError::BadPassword);
    }
    let mut salt = [0u8; 16];
    ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut salt)
        .map_err(|_| UsersError::Hash("the system's random source failed".into()))?;
    let salt = SaltString::encode_b64(&salt).map_err(|e| UsersError::Hash(e.to_string()))?;
    argon2::Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .map(|h| h.to_string())
        .map_err(|e| UsersError::Hash(e.to_string()))
}

/// Whether `password` matches `hash`. Takes tens of milliseconds by design: call it off the
/// async runtime.
pub fn verify_password(password: &str, hash: &str) -> bool {
    if password.len() > MAX_PASSWORD {
        return false;
    }
    PasswordHash::new(hash).is_ok_and(|parsed| {
        argon2::Argon2::default()
            .verify_password(password.as_bytes(), &parsed)
            .is_ok()
    })
}

/// A random password of 24 bytes in URL-safe base64 (32 characters), for `users add` without
/// one given.
pub fn generate_password() -> Result<String, UsersError> {
    let mut bytes = [0u8; 24];
    ring::rand::SecureRandom::fill(&ring::rand::SystemRandom::new(), &mut bytes)
        .map_err(|_| UsersError::Hash("the system's random source failed".into()))?;
    Ok(crate::link::session::base64url(&bytes))
}

impl Users {
    /// The file's users; a missing file is an empty list.
    pub fn load(path: &Path) -> Result<Self, UsersError> {
        let bytes = match std::fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Self::default()),
            Err(source) => {
                return Err(UsersError::Read {
                    path: path.to_owned(),
                    source,
                });
            }
        };
        let corrupt = |why: String| UsersError::Corrupt {
            path: path.to_owned(),
            why,
        };
        let file: UsersFile = serde_json::from_slice(&bytes).map_err(|e| corrupt(e.to_string()))?;
        if file.format != FORMAT {
            return Err(corrupt(format!("format {:?}, expected {FORMAT:?}", file.format)));
        }
        let mut seen = std::collections::HashSet::new();
        for u in &file.users {
            check_name(&u.name).map_err(|e| corrupt(e.to_string()))?;
            if !seen.insert(u.name.as_str()) {
                return Err(corrupt(format!("{} is listed twice", u.name)));
            }
            PasswordHash::new(&u.hash).map_err(|e| corrupt(format!("{}'s hash: {e}", u.name)))?;
        }
        Ok(Self { users: file.users })
    }

    /// Load the file, change it with `change` and save it, holding an exclusive lock on a
    /// `<file>.lock` beside it throughout, so two `saner users` edits at once cannot both
    /// read the old list and the second save drop the first one's change. Nothing is saved
    /// when `change` fails. Readers (the front) do not lock: every save replaces the file
    /// whole, so they see the old list or the new one.
    pub fn edit<T>(
        path: &Path,
        change: impl FnOnce(&mut Self) -> Result<T, UsersError>,
    ) -> Result<T, UsersError> {
        let write = |source| UsersError::Write {
            path: path.to_owned(),
            source,
        };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(write)?;
        }
        let mut lock_name = path.as_os_str().to_owned();
        lock_name.push(".lock");
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(PathBuf::from(lock_name))
            .map_err(write)?;
        // Released when `lock` is closed, also if this process dies.
        lock.lock().map_err(write)?;
        let mut users = Self::load(path)?;
        let value = change(&mut users)?;
        users.save(path)?;
        Ok(value)
    }

    pub fn save(&self, path: &Path) -> Result<(), UsersError> {
        let write = |source| UsersError::Write {
            path: path.to_owned(),
            source,
        };
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(write)?;
        }
        let file = UsersFile {
            format: FORMAT.into(),
            users: self.users.clone(),
        };
        let mut bytes = serde_json::to_vec_pretty(&file).map_err(|e| write(std::io::Error::other(e)))?;
        bytes.push(b'\n');
        write_private_atomically(path, &bytes).map_err(write)
    }

    pub fn get(&self, name: &str) -> Option<&User> {
        self.users.iter().find(|u| u.name == name)
    }

    /// Add `name`, or with `replace` give an existing one a new password and role.
    pub fn add(&mut self, name: &str, role: Role, password: &str, replace: bool) -> Result<(), UsersError> {
        check_name(name)?;
        let hash = hash_password(password)?;
        let added_unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or_default();
        let user = User {
            name: name.to_owned(),
            role,
            hash,
            added_unix,
        };
        match self.users.iter_mut().find(|u| u.name == name) {
            Some(_) if !replace => Err(UsersError::Exists(name.to_owned())),
            Some(existing) => {
                *existing = user;
                Ok(())
            }
            None => {
                self.users.push(user);
                Ok(())
            }
        }
    }

    pub fn remove(&mut self, name: &str) -> Result<(), UsersError> {
        let before = self.users.len();
        self.users.retain(|u| u.name != name);
        if self.users.len() == before {
            return Err(UsersError::Unknown(name.to_owned()));
        }
        Ok(())
    }
}

/// Where Saner keeps its users and its generated certificate: `$SANER_CONFIG_DIR`, else
/// `$XDG_CONFIG_HOME/saner`, else `~/.config/saner`.
pub fn config_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("SANER_CONFIG_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CONFIG_HOME").filter(|d| !d.is_empty()) {
        return PathBuf::from(d).join("saner");
    }
    let home = std::env::var_os("HOME")
        .map(PathBuf::from)
        .unwrap_or_else(|| ".".into());
    home.join(".config").join("saner")
}

/// The users file: `--users`, else `users.json` in [`config_dir`].
pub fn users_path(given: Option<&Path>) -> PathBuf {
    given
        .map(Path::to_owned)
        .unwrap_or_else(|| config_dir().join("users.json"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tempdir() -> PathBuf {
        crate::store::tests::tempdir()
    }

    #[test]
    fn users_are_added_kept_hashed_and_removed() {
        let dir = tempdir();
        let path = dir.join("sub").join("users.json");
        let mut users = Users::load(&path).expect("a missing file is empty");
        assert!(users.users.is_empty());
        users
            .add("ada", Role::Operator, "correct horse battery", false)
            .expect("added");
        users
            .add("bo", Role::Viewer, "another long secret", false)
            .expect("added");
        assert!(matches!(
            users.add("ada", Role::Viewer, "correct horse battery", false),
            Err(UsersError::Exists(_))
        ));
        users.save(&path).expect("saved");
        let text = std::fs::read_to_string(&path).expect("read");
        assert!(!text.contains("correct horse"), "no password in the file");
        assert!(text.contains("$argon2id$"));
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&path).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);

        let back = Users::load(&path).expect("loads");
        assert_eq!(back, users);
        let ada = back.get("ada").expect("ada");
        assert!(verify_password("correct horse battery", &ada.hash));
        assert!(!verify_password("correct horse batterY", &ada.hash));
        let mut back = back;
        back.remove("bo").expect("removed");
        assert!(matches!(back.remove("bo"), Err(UsersError::Unknown(_))));
        assert!(back.get("bo").is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Eight edits at once, each adding its own user (the argon2 hash inside the edit makes
    /// every read-modify-write overlap the others'): without the lock most saves would drop
    /// the users the others added.
    #[test]
    fn edits_at_once_keep_every_change() {
        let dir = tempdir();
        let path = dir.join("users.json");
        let names: Vec<String> = (0..8).map(|i| format!("user-{i}")).collect();
        std::thread::scope(|scope| {
            for name in &names {
                let path = &path;
                scope.spawn(move || {
                    Users::edit(path, |users| {
                        users.add(name, Role::Viewer, "a long enough secret", false)
                    })
                    .expect("edit");
                });
            }
        });
        let users = Users::load(&path).expect("loads");
        let mut saved: Vec<&str> = users.users.iter().map(|u| u.name.as_str()).collect();
        saved.sort_unstable();
        assert_eq!(saved, names.iter().map(String::as_str).collect::<Vec<_>>());
        // A failed change saves nothing.
        let before = std::fs::read(&path).expect("read");
        assert!(matches!(
            Users::edit(&path, |users| users.add(
                "user-0",
                Role::Operator,
                "a long enough secret",
                false
            )),
            Err(UsersError::Exists(_))
        ));
        assert_eq!(std::fs::read(&path).expect("read"), before);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_names_passwords_and_files_are_refused_and_nothing_is_replaced() {
        let mut users = Users::default();
        for bad in ["", "a b", "ädä", "a/b", &"x".repeat(65)] {
            assert!(matches!(
                users.add(bad, Role::Viewer, "long enough secret", false),
                Err(UsersError::BadName(_))
            ));
        }
        assert!(matches!(
            users.add("ada", Role::Viewer, "short", false),
            Err(UsersError::BadPassword)
        ));
        let dir = tempdir();
        let path = dir.join("users.json");
        for corrupt in [
            &b"{not json"[..],
            br#"{"format":"other/1","users":[]}"#,
            br#"{"format":"saner-users/1","users":[{"name":"a","role":"viewer","hash":"plain","added_unix":0}]}"#,
            br#"{"format":"saner-users/1","users":[{"name":"a","role":"admin","hash":"x","added_unix":0}]}"#,
        ] {
            std::fs::write(&path, corrupt).expect("write");
            assert!(matches!(Users::load(&path), Err(UsersError::Corrupt { .. })));
            assert_eq!(std::fs::read(&path).expect("read"), corrupt, "left as it was");
        }
        assert!(!verify_password("x", "not a hash"));
        let generated = generate_password().expect("random");
        assert_eq!(generated.len(), 32);
        assert!(hash_password(&generated).is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
