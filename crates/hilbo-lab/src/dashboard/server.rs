//! The axum routes of the dashboard (see the module above for the table).

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::WatchStream;

use axum::extract::connect_info::{ConnectInfo, Connected};
use axum::serve::IncomingStream;

use super::auth::{Access, PostHeaders, Refusal, check, check_post, host_allowed};
use super::{Shared, lock, page};
use crate::engine::{OperatorCommand, Phase};

/// How often a changed state is sent at most.
const PUBLISH_EVERY: Duration = Duration::from_millis(200);

pub(crate) async fn serve(listener: tokio::net::TcpListener, shared: Arc<Shared>) {
    let app = Router::new()
        .route("/", get(index))
        .route("/api/state", get(state))
        .route("/api/events", get(events))
        .route("/api/command", post(command))
        .layer(middleware::from_fn_with_state(shared.clone(), authorise))
        .with_state(shared);
    // The server ends with its runtime; an accept error is not recoverable.
    let _ = axum::serve(
        listener,
        app.into_make_service_with_connect_info::<ArrivedOn>(),
    )
    .await;
}

/// The local address a connection arrived on (the concrete interface
/// address, also when the server is bound to `0.0.0.0` or `::`).
#[derive(Debug, Clone, Copy)]
struct ArrivedOn(Option<std::net::SocketAddr>);

impl Connected<IncomingStream<'_, tokio::net::TcpListener>> for ArrivedOn {
    fn connect_info(stream: IncomingStream<'_, tokio::net::TcpListener>) -> Self {
        Self(stream.io().local_addr().ok())
    }
}

/// Send the state whenever the hooks changed it, at most every
/// [`PUBLISH_EVERY`].
pub(crate) async fn publisher(shared: Arc<Shared>) {
    let mut every = tokio::time::interval(PUBLISH_EVERY);
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        every.tick().await;
        if shared.dirty.load(Ordering::SeqCst) {
            shared.publish();
        }
    }
}

fn json_response(status: StatusCode, body: serde_json::Value) -> Response {
    (status, axum::Json(body)).into_response()
}

fn header_str(headers: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    headers.get(name).and_then(|v| v.to_str().ok())
}

fn refuse(status: StatusCode, error: String) -> Response {
    json_response(status, serde_json::json!({ "error": error }))
}

/// The checks of [`super::auth`], in its order: Host, then the read token
/// (GET) or the same-origin, JSON and control-token checks (POST).
async fn authorise(State(shared): State<Arc<Shared>>, req: Request, next: Next) -> Response {
    let headers = req.headers();
    let arrived = req
        .extensions()
        .get::<ConnectInfo<ArrivedOn>>()
        .and_then(|c| c.0.0);
    let host = header_str(headers, header::HOST).unwrap_or("");
    let host_ok = arrived.is_some_and(|local| host_allowed(host, local));
    if !host_ok {
        return refuse(
            StatusCode::MISDIRECTED_REQUEST,
            format!(
                "this dashboard is not served under the host `{host}`: open it by the address `hilbo run` printed"
            ),
        );
    }
    if req.method() == Method::POST {
        let h = PostHeaders {
            host,
            origin: header_str(headers, header::ORIGIN),
            sec_fetch_site: headers.get("sec-fetch-site").and_then(|v| v.to_str().ok()),
            content_type: header_str(headers, header::CONTENT_TYPE),
            authorization: header_str(headers, header::AUTHORIZATION),
        };
        return match check_post(&shared.token, &h) {
            Ok(()) => next.run(req).await,
            Err(Refusal::CrossOrigin(why)) => refuse(StatusCode::FORBIDDEN, why),
            Err(Refusal::NotJson(why)) => refuse(StatusCode::UNSUPPORTED_MEDIA_TYPE, why),
            Err(Refusal::MissingToken) => refuse(
                StatusCode::UNAUTHORIZED,
                "a command needs the session token in `Authorization: Bearer TOKEN` (the dashboard page sends it)".into(),
            ),
            Err(Refusal::WrongToken) => refuse(StatusCode::FORBIDDEN, "wrong token".into()),
        };
    }
    let expected = shared.reads_need_token.then_some(shared.token.as_str());
    match check(
        expected,
        header_str(headers, header::AUTHORIZATION),
        req.uri().query(),
    ) {
        Access::Granted => next.run(req).await,
        Access::Missing => refuse(
            StatusCode::UNAUTHORIZED,
            "this dashboard needs its token: open the address printed by `hilbo run` (…/?token=…)"
                .into(),
        ),
        Access::Wrong => refuse(StatusCode::FORBIDDEN, "wrong token".into()),
    }
}

async fn index(State(shared): State<Arc<Shared>>) -> Response {
    let mut r = Html(page::live_page(&shared.token)).into_response();
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    r
}

async fn state(State(shared): State<Arc<Shared>>) -> Response {
    let mut r = shared.state_json().into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    r
}

async fn events(
    State(shared): State<Arc<Shared>>,
) -> Sse<impl tokio_stream::Stream<Item = Result<SseEvent, Infallible>>> {
    let stream = WatchStream::new(shared.tx.subscribe())
        .map(|json| Ok(SseEvent::default().event("state").data(json.as_ref())));
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(10)))
}

/// Check a command against the session; `Err((status, message))` refuses it.
pub(crate) fn vet(shared: &Shared, body: &[u8]) -> Result<OperatorCommand, (StatusCode, String)> {
    let command: OperatorCommand = serde_json::from_slice(body).map_err(|e| {
        (
            StatusCode::BAD_REQUEST,
            format!(
                "not a command ({e}); send {{\"command\": \"pause\" | \"resume\" | \"skip\" | \"stop\"}}, {{\"command\": \"override\", \"setting\": [..]}} or {{\"command\": \"invalidate\", \"evaluation\": N or null, \"reason\": \"..\"}}"
            ),
        )
    })?;
    {
        let m = lock(&shared.model);
        if !m.state().live || m.state().phase == Phase::Done {
            return Err((StatusCode::CONFLICT, "the session is over".into()));
        }
    }
    if let OperatorCommand::Invalidate { evaluation, reason } = &command {
        crate::engine::check_invalid_reason(reason).map_err(|why| {
            (
                StatusCode::BAD_REQUEST,
                format!("invalidation refused: {why}"),
            )
        })?;
        let m = lock(&shared.model);
        let s = m.state();
        let current = s.current.as_ref().map(|c| c.index);
        match evaluation {
            None if current.is_none() => {
                return Err((
                    StatusCode::CONFLICT,
                    "invalidation refused: no evaluation is being measured".into(),
                ));
            }
            Some(i) if current != Some(*i) => match s.evaluations.iter().find(|e| e.index == *i) {
                None => {
                    return Err((
                        StatusCode::BAD_REQUEST,
                        format!("invalidation refused: there is no evaluation {i}"),
                    ));
                }
                Some(e) if e.invalid.is_some() => {
                    return Err((
                        StatusCode::CONFLICT,
                        format!("invalidation refused: evaluation {i} is already invalid"),
                    ));
                }
                Some(_) => {}
            },
            _ => {}
        }
    }
    if let OperatorCommand::Override { setting } = &command {
        let config = lock(&shared.config);
        let Some(config) = config.as_ref() else {
            return Err((
                StatusCode::SERVICE_UNAVAILABLE,
                "the session has not started yet".into(),
            ));
        };
        crate::engine::view::check_setting(config, setting)
            .map_err(|why| (StatusCode::BAD_REQUEST, format!("override refused: {why}")))?;
    }
    Ok(command)
}

async fn command(State(shared): State<Arc<Shared>>, body: Bytes) -> Response {
    match vet(&shared, &body) {
        Ok(c) => {
            let sent = lock(&shared.commands).send(c.clone());
            match sent {
                Ok(()) => json_response(StatusCode::ACCEPTED, serde_json::json!({"queued": c})),
                Err(_) => json_response(
                    StatusCode::CONFLICT,
                    serde_json::json!({"error": "the session is over"}),
                ),
            }
        }
        Err((status, error)) => json_response(status, serde_json::json!({"error": error})),
    }
}
