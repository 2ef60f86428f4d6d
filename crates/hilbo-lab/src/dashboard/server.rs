//! The axum routes of the dashboard (see the module above for the table).

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use tokio_stream::StreamExt;
use tokio_stream::wrappers::WatchStream;

use super::auth::{Access, check};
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
    let _ = axum::serve(listener, app).await;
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

async fn authorise(State(shared): State<Arc<Shared>>, req: Request, next: Next) -> Response {
    let authorization = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    match check(shared.token.as_deref(), authorization, req.uri().query()) {
        Access::Granted => next.run(req).await,
        Access::Missing => json_response(
            StatusCode::UNAUTHORIZED,
            serde_json::json!({"error": "this dashboard needs its token: open the address printed by `hilbo run` (…/?token=…)"}),
        ),
        Access::Wrong => json_response(
            StatusCode::FORBIDDEN,
            serde_json::json!({"error": "wrong token"}),
        ),
    }
}

async fn index() -> Response {
    let mut r = Html(page::live_page()).into_response();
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
                "not a command ({e}); send {{\"command\": \"pause\" | \"resume\" | \"skip\" | \"stop\"}} or {{\"command\": \"override\", \"setting\": [..]}}"
            ),
        )
    })?;
    {
        let m = lock(&shared.model);
        if !m.state().live || m.state().phase == Phase::Done {
            return Err((StatusCode::CONFLICT, "the session is over".into()));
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
