//! The login page and form: a session cookie for a user whose password matches.

use super::*;
use crate::link::session::{self};
use std::net::SocketAddr;
use tokio::io::{AsyncRead, AsyncWrite};

pub(super) fn login_page(robot: &str, message: &str) -> String {
    LOGIN_PAGE
        .replace("{{robot}}", &html_escape(robot))
        .replace("{{message}}", &html_escape(message))
}

/// `POST /login`: a session cookie and the page, or the login page again with why not.
pub(super) async fn login<S>(
    mut stream: S,
    peer: SocketAddr,
    head: Head,
    rest: Vec<u8>,
    config: &FrontConfig,
) -> Result<(), FrontError>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let Some(sessions) = &config.sessions else {
        return Response::text("303 See Other", "this agent needs no login")
            .with("Location", "/".into())
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
    };
    if !head.same_origin() {
        tracing::warn!(%peer, "refused a login posted from another origin");
        return Response::text("403 Forbidden", "the form's origin is not this agent")
            .send(&mut stream)
            .await
            .map_err(FrontError::from);
    }
    let body = match tokio::time::timeout(HEAD_TIMEOUT, read_body(&mut stream, &head, rest)).await {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => {
            return Response::text("400 Bad Request", &e.to_string())
                .send(&mut stream)
                .await
                .map_err(FrontError::from);
        }
        Err(_) => return Err("no login body within 10 s".into()),
    };
    let fields = session::form_fields(&body).unwrap_or_default();
    let (name, password) = (
        fields.get("name").map(String::as_str).unwrap_or_default(),
        fields.get("password").map(String::as_str).unwrap_or_default(),
    );
    match sessions.login(peer.ip(), name, password).await {
        Ok((token, signed)) => {
            tracing::info!(%peer, user = signed.user, role = %signed.role, "signed in");
            Response::text("303 See Other", "signed in")
                .with("Location", "/".into())
                .with("Set-Cookie", session::set_cookie(&token))
                .send(&mut stream)
                .await
                .map_err(FrontError::from)
        }
        Err(e) => {
            // Not the name: a password typed into the name field must not reach the log.
            tracing::warn!(%peer, "login refused: {e}");
            let status = match e {
                session::LoginError::Throttled(_) => "429 Too Many Requests",
                _ => "401 Unauthorized",
            };
            let page = login_page(config.keys.robot(), &e.to_string());
            Response::new(status, "text/html; charset=utf-8", page.as_bytes())
                .send(&mut stream)
                .await
                .map_err(FrontError::from)
        }
    }
}
