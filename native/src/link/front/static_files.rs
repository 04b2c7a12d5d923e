//! The page's static files, from the www folder only.

use super::*;
use std::path::Path;

/// The file a path names under `www`, refusing anything that could leave it.
pub(super) async fn static_file(www: &Path, path: &str) -> Result<(&'static str, Vec<u8>), &'static str> {
    let relative = if path == "/" {
        "index.html"
    } else {
        path.strip_prefix('/').unwrap_or(path)
    };
    let safe = !relative.is_empty()
        && relative.split('/').all(|c| {
            !c.is_empty()
                && !c.starts_with('.')
                && c.bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b))
        });
    if !safe {
        return Err("404 Not Found");
    }
    let extension = relative.rsplit_once('.').map(|(_, e)| e).unwrap_or_default();
    let content_type = STATIC_CONTENT_TYPES
        .iter()
        .find(|(e, _)| *e == extension)
        .map(|(_, t)| *t)
        .ok_or("404 Not Found")?;
    match tokio::fs::read(www.join(relative)).await {
        Ok(body) => Ok((content_type, body)),
        Err(_) => Err("404 Not Found"),
    }
}
