//! The console's HTTP server (axum on a one-thread tokio runtime of its own): the page and its
//! script and style (embedded in the binary), the view as JSON, actions, camera frames, and a
//! WebSocket that sends the view on every change (at once for a new screen or episode, at most
//! ten times a second for ticks).
//!
//! **Security.** It binds to loopback unless told otherwise; on any other address a token is
//! required (`--token`, or one made at start and printed), on every request and WebSocket: as
//! `?token=` (the page then keeps it in a same-site cookie), an `Authorization: Bearer` header
//! or that cookie. On loopback the `Host` must be a loopback name (no DNS rebinding). Actions and
//! WebSockets carry an `Origin` that must be this server's. One console acts at a time: the first
//! connection holds control, the others are read-only and say so ([`super::Console::connect`]).
//!
//! **The episode API** (`robot = "external"`): `/v1/…`, under the same rules, for the lab's code
//! that runs the episodes ([`crate::campaign::external`]); `GET /v1/openapi.json` describes it.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Bytes;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use serde_json::json;

use super::{Console, Refusal, Request};
use crate::campaign::external::{ApiError, External, MAX_RECORDING_BYTES};

const INDEX: &str = include_str!("assets/index.html");
const SCRIPT: &str = include_str!("assets/console.js");
const STYLE: &str = include_str!("assets/console.css");

/// Where and how the console listens.
#[derive(Clone, Debug)]
pub struct Options {
    /// The address (default `127.0.0.1:7878`).
    pub bind: SocketAddr,
    /// The token every request must carry (required off loopback).
    pub token: Option<String>,
}

/// The running server: its address; dropping it stops the server.
pub struct Server {
    /// The address it listens on (the port chosen when bound to port 0).
    pub addr: SocketAddr,
    /// The token, if one is required.
    pub token: Option<String>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// The URL to open (with the token).
    pub fn url(&self) -> String {
        match &self.token {
            Some(t) => format!("http://{}/?token={t}", self.addr),
            None => format!("http://{}/", self.addr),
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A token of 32 hex digits from the system's random source.
pub fn new_token() -> std::io::Result<String> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut bytes)?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// The token a server requires: the one given (checked), else a new one off loopback, else none.
pub fn token_for(loopback: bool, given: Option<&str>) -> std::io::Result<Option<String>> {
    match given {
        Some(t) if t.len() < 16 || !t.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_') => {
            Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "token: at least 16 characters of A-Z, a-z, 0-9, - and _",
            ))
        }
        Some(t) => Ok(Some(t.to_owned())),
        None if loopback => Ok(None),
        None => Ok(Some(new_token()?)),
    }
}

#[derive(Clone)]
struct App {
    console: Console,
    external: Option<External>,
    token: Option<String>,
    loopback: bool,
}

/// Starts the server for `console`, with the episode API of `external` when the campaign's robot
/// is the lab's own code. Off loopback without a token, one is made.
pub fn serve(console: Console, external: Option<External>, options: &Options) -> std::io::Result<Server> {
    let loopback = options.bind.ip().is_loopback();
    let token = token_for(loopback, options.token.as_deref())?;
    let listener = std::net::TcpListener::bind(options.bind)?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let app = App { console, external, token: token.clone(), loopback };
    let router = Router::new()
        .route("/", get(index))
        .route("/console.js", get(|| async { asset(SCRIPT, "text/javascript; charset=utf-8") }))
        .route("/console.css", get(|| async { asset(STYLE, "text/css; charset=utf-8") }))
        .route("/api/state", get(state))
        .route("/api/action", post(action))
        .route("/api/camera/{index}", get(camera))
        .route("/api/timings", get(timings))
        .route("/api/ws", get(ws))
        .route("/v1/openapi.json", get(openapi))
        .route("/v1/episodes/next", get(next_episode))
        .route("/v1/episodes/{id}/{file}", get(model))
        .route(
            "/v1/episodes/{id}/recording",
            put(recording).layer(axum::extract::DefaultBodyLimit::max(MAX_RECORDING_BYTES + 1)),
        )
        .route("/v1/episodes/{id}/report", post(report))
        .route("/v1/episodes/{id}/abort", post(abort))
        .fallback(|| async { (StatusCode::NOT_FOUND, axum::Json(json!({"error": "no such page"}))) })
        .with_state(app);
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let thread = std::thread::Builder::new().name("console".into()).spawn(move || {
        runtime.block_on(async move {
            let listener = match tokio::net::TcpListener::from_std(listener) {
                Ok(l) => l,
                Err(e) => {
                    log::error!("console: {e}");
                    return;
                }
            };
            let shutdown = async move {
                let _ = stopped.await;
            };
            if let Err(e) = axum::serve(listener, router).with_graceful_shutdown(shutdown).await {
                log::error!("console: {e}");
            }
        });
    })?;
    Ok(Server { addr, token, stop: Some(stop), thread: Some(thread) })
}

fn asset(body: &'static str, mime: &'static str) -> Response {
    ([(header::CONTENT_TYPE, mime), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

fn error(status: StatusCode, text: impl Into<String>) -> Response {
    (status, axum::Json(json!({ "error": text.into() }))).into_response()
}

fn query_token(uri: &Uri) -> Option<&str> {
    uri.query()?.split('&').find_map(|kv| kv.strip_prefix("token="))
}

fn cookie_token(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .find_map(|kv| kv.trim().strip_prefix("mulligan_token="))
}

/// Compares without stopping at the first difference.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl App {
    /// The checks every request passes; `mutating` = an action or a WebSocket (Origin checked).
    fn check(&self, headers: &HeaderMap, uri: &Uri, mutating: bool) -> Result<(), Response> {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok()).unwrap_or("");
        if self.loopback {
            let name = host.rsplit_once(':').map_or(host, |(n, _)| n);
            if !matches!(name, "127.0.0.1" | "localhost" | "[::1]") {
                return Err(error(StatusCode::FORBIDDEN, format!("host: {host:?} is not this machine's loopback")));
            }
        }
        if let Some(token) = &self.token {
            let bearer = headers
                .get(header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.strip_prefix("Bearer "));
            let given = bearer.or_else(|| query_token(uri)).or_else(|| cookie_token(headers));
            if !given.is_some_and(|g| same(g, token)) {
                return Err(error(
                    StatusCode::UNAUTHORIZED,
                    "token: missing or wrong (open the URL the runner printed)",
                ));
            }
        }
        if mutating && let Some(origin) = headers.get(header::ORIGIN) {
            let want = format!("http://{host}");
            if origin.to_str().ok() != Some(want.as_str()) {
                return Err(error(StatusCode::FORBIDDEN, format!("origin: {origin:?} is not this console ({want})")));
            }
        }
        Ok(())
    }
}

async fn index(State(app): State<App>, headers: HeaderMap, uri: Uri) -> Response {
    if let Err(r) = app.check(&headers, &uri, false) {
        return r;
    }
    let mut response = asset(INDEX, "text/html; charset=utf-8");
    if let Some(t) = query_token(&uri)
        && let Ok(v) = HeaderValue::from_str(&format!("mulligan_token={t}; HttpOnly; SameSite=Strict; Path=/"))
    {
        response.headers_mut().insert(header::SET_COOKIE, v);
    }
    response
}

async fn state(State(app): State<App>, headers: HeaderMap, uri: Uri) -> Response {
    if let Err(r) = app.check(&headers, &uri, false) {
        return r;
    }
    app.console.refresh();
    axum::Json(app.console.view().0).into_response()
}

async fn timings(State(app): State<App>, headers: HeaderMap, uri: Uri) -> Response {
    if let Err(r) = app.check(&headers, &uri, false) {
        return r;
    }
    axum::Json(app.console.timings()).into_response()
}

async fn camera(State(app): State<App>, Path(index): Path<usize>, headers: HeaderMap, uri: Uri) -> Response {
    if let Err(r) = app.check(&headers, &uri, false) {
        return r;
    }
    match app.console.frame(index) {
        Some(f) => {
            ([(header::CONTENT_TYPE, f.mime), (header::CACHE_CONTROL, "no-store")], f.bytes.to_vec()).into_response()
        }
        None => error(StatusCode::NOT_FOUND, format!("camera {index}: no frame yet")),
    }
}

async fn action(State(app): State<App>, headers: HeaderMap, uri: Uri, body: Bytes) -> Response {
    if let Err(r) = app.check(&headers, &uri, true) {
        return r;
    }
    let request: Request = match serde_json::from_slice(&body) {
        Ok(r) => r,
        Err(e) => return error(StatusCode::BAD_REQUEST, format!("request: {e}")),
    };
    let console = app.console.clone();
    // The console's lock is held briefly; a blocking section keeps the runtime responsive.
    match tokio::task::spawn_blocking(move || console.act(&request)).await {
        Ok(Ok(text)) => axum::Json(json!({ "ok": text })).into_response(),
        Ok(Err(r @ Refusal::NotHolder)) => error(StatusCode::FORBIDDEN, r.to_string()),
        Ok(Err(r @ Refusal::Invalid(_))) => error(StatusCode::BAD_REQUEST, r.to_string()),
        Ok(Err(r @ Refusal::Conflict(_))) => error(StatusCode::CONFLICT, r.to_string()),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

/// The episode API's answer to a refusal: its status and `{"error", "field"}`.
fn refused(e: ApiError) -> Response {
    let status = StatusCode::from_u16(e.status).unwrap_or(StatusCode::BAD_REQUEST);
    (status, axum::Json(crate::campaign::external::ErrorBody::from(&e))).into_response()
}

/// The checks, and the API of an external robot (404 on any other campaign).
fn api(app: &App, headers: &HeaderMap, uri: &Uri) -> Result<External, Response> {
    app.check(headers, uri, true)?;
    app.external.clone().ok_or_else(|| {
        error(StatusCode::NOT_FOUND, "robot: this campaign's robot is not external (the /v1/ episode API is off)")
    })
}

/// Runs `f` off the server's thread (a report parses its recording) and answers with its result.
async fn blocking(f: impl FnOnce() -> Result<Response, ApiError> + Send + 'static) -> Response {
    match tokio::task::spawn_blocking(f).await {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => refused(e),
        Err(e) => error(StatusCode::INTERNAL_SERVER_ERROR, e.to_string()),
    }
}

async fn openapi(State(app): State<App>, headers: HeaderMap, uri: Uri) -> Response {
    if let Err(r) = app.check(&headers, &uri, false) {
        return r;
    }
    axum::Json(crate::campaign::external::openapi()).into_response()
}

async fn next_episode(State(app): State<App>, headers: HeaderMap, uri: Uri) -> Response {
    match api(&app, &headers, &uri) {
        Ok(x) => axum::Json(x.next()).into_response(),
        Err(r) => r,
    }
}

async fn model(
    State(app): State<App>,
    Path((id, file)): Path<(String, String)>,
    headers: HeaderMap,
    uri: Uri,
) -> Response {
    let x = match api(&app, &headers, &uri) {
        Ok(x) => x,
        Err(r) => return r,
    };
    let critic = match file.as_str() {
        "actor.onnx" => false,
        "critic.onnx" => true,
        _ => return error(StatusCode::NOT_FOUND, format!("{file}: an episode has actor.onnx and critic.onnx")),
    };
    blocking(move || {
        let bytes = x.model(&id, critic)?;
        Ok(([(header::CONTENT_TYPE, "application/octet-stream")], bytes).into_response())
    })
    .await
}

async fn recording(
    State(app): State<App>,
    Path(id): Path<String>,
    headers: HeaderMap,
    uri: Uri,
    body: Bytes,
) -> Response {
    match api(&app, &headers, &uri) {
        Ok(x) => {
            blocking(move || {
                x.upload(&id, body.to_vec()).map(|()| axum::Json(json!({ "ok": "recording taken" })).into_response())
            })
            .await
        }
        Err(r) => r,
    }
}

async fn report(State(app): State<App>, Path(id): Path<String>, headers: HeaderMap, uri: Uri, body: Bytes) -> Response {
    match api(&app, &headers, &uri) {
        Ok(x) => {
            blocking(move || x.report(&id, &body).map(|()| axum::Json(json!({ "ok": "reported" })).into_response()))
                .await
        }
        Err(r) => r,
    }
}

async fn abort(State(app): State<App>, Path(id): Path<String>, headers: HeaderMap, uri: Uri, body: Bytes) -> Response {
    match api(&app, &headers, &uri) {
        Ok(x) => {
            blocking(move || x.abort(&id, &body).map(|()| axum::Json(json!({ "ok": "aborted" })).into_response())).await
        }
        Err(r) => r,
    }
}

async fn ws(
    State(app): State<App>,
    headers: HeaderMap,
    uri: Uri,
    upgrade: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Response {
    // The checks first, so a refused caller learns nothing from the upgrade's own errors.
    if let Err(r) = app.check(&headers, &uri, true) {
        return r;
    }
    match upgrade {
        Ok(u) => u.on_upgrade(move |socket| push(app.console, socket)),
        Err(e) => error(StatusCode::BAD_REQUEST, format!("websocket: {e}")),
    }
}

/// Sends the view on every change until the socket closes: a new screen or episode at once,
/// ticks (steps, time, camera frames) at most ten times a second.
async fn push(console: Console, mut socket: WebSocket) {
    const TICK: Duration = Duration::from_millis(100);
    let (client, _) = console.connect();
    let mut changes = console.subscribe();
    let mut sent_seq = None;
    let mut last_sent = Instant::now() - TICK;
    loop {
        console.refresh();
        let seq = console.screen_seq();
        if sent_seq != Some(seq) || last_sent.elapsed() >= TICK {
            let (view, seq) = console.view();
            let text = json!({ "client": client, "operator": console.holds(client), "view": view }).to_string();
            if socket.send(Message::Text(text.into())).await.is_err() {
                break;
            }
            sent_seq = Some(seq);
            last_sent = Instant::now();
        }
        // Wake on a change, a message from the browser (or its close), or the next tick.
        let wait = TICK.saturating_sub(last_sent.elapsed()).max(Duration::from_millis(1));
        tokio::select! {
            r = changes.changed() => if r.is_err() { break },
            m = socket.recv() => match m {
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => break,
                Some(Ok(_)) => {}
            },
            () = tokio::time::sleep(wait) => {}
        }
    }
    console.disconnect(client);
}

#[cfg(test)]
mod tests {
    use std::io::{Read, Write};

    use mulligan_core::episode::EpisodePurpose;
    use mulligan_core::space::{Dimension, ResetSpace};
    use mulligan_core::task::{Metric, PlacedObject, Placement, Point, Pose, Stage, Table, TaskInfo};

    use super::*;
    use crate::console::EpisodeSetup;

    fn info() -> TaskInfo {
        TaskInfo {
            id: "toy".into(),
            name: "TOY".into(),
            version: "0.1.0".into(),
            description: "a box on a table".into(),
            space: ResetSpace::new(vec![Dimension::linear("box_x", "m", -0.1, 0.1)]).unwrap(),
            stages: vec![
                Stage { name: "grasp".into(), description: "held".into() },
                Stage { name: "place".into(), description: "placed".into() },
            ],
            metric: Metric::Binary,
            table: Table { width: 0.8, depth: 0.8 },
        }
    }

    fn placement(x: f64) -> Placement {
        let square = vec![
            Point { x: -0.02, y: -0.02 },
            Point { x: 0.02, y: -0.02 },
            Point { x: 0.02, y: 0.02 },
            Point { x: -0.02, y: 0.02 },
        ];
        Placement {
            objects: vec![PlacedObject {
                name: "box".into(),
                kind: "box".into(),
                pose: Pose { x, y: 0.0, z: 0.0, yaw: 0.0 },
                outlines: vec![square],
                height: 0.04,
            }],
        }
    }

    /// One HTTP/1.1 request to `addr`; the status code and body.
    fn http(addr: SocketAddr, method: &str, path: &str, headers: &[(&str, &str)], body: &str) -> (u16, String) {
        let mut stream = std::net::TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut req = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\nContent-Length: {}\r\n", body.len());
        if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
            req += &format!("Host: {addr}\r\n");
        }
        for (k, v) in headers {
            req += &format!("{k}: {v}\r\n");
        }
        req += "\r\n";
        req += body;
        stream.write_all(req.as_bytes()).unwrap();
        let mut text = String::new();
        let _ = stream.read_to_string(&mut text);
        let status = text.split_whitespace().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0);
        let body = text.split_once("\r\n\r\n").map_or("", |(_, b)| b).to_owned();
        (status, body)
    }

    fn loopback(token: Option<&str>) -> Options {
        Options { bind: "127.0.0.1:0".parse().unwrap(), token: token.map(str::to_owned) }
    }

    #[test]
    fn without_the_token_every_request_is_refused() {
        let console = Console::simulator("c", &info(), 1);
        let server = serve(console, None, &loopback(Some("0123456789abcdef0123"))).unwrap();
        let a = server.addr;
        for path in ["/", "/api/state", "/api/timings", "/api/camera/0", "/api/ws"] {
            assert_eq!(http(a, "GET", path, &[], "").0, 401, "{path}");
            assert_eq!(http(a, "GET", &format!("{path}?token=wrong-token-000000"), &[], "").0, 401, "{path}");
        }
        assert_eq!(http(a, "POST", "/api/action", &[], r#"{"client":1,"action":"pause"}"#).0, 401);
        assert_eq!(http(a, "GET", "/?token=0123456789abcdef0123", &[], "").0, 200);
        assert_eq!(http(a, "GET", "/api/state", &[("Authorization", "Bearer 0123456789abcdef0123")], "").0, 200);
        assert_eq!(http(a, "GET", "/api/state", &[("Cookie", "x=1; mulligan_token=0123456789abcdef0123")], "").0, 200);
        // The page keeps the token in a same-site cookie for its fetches and its WebSocket.
        let mut s = std::net::TcpStream::connect(a).unwrap();
        write!(s, "GET /?token=0123456789abcdef0123 HTTP/1.1\r\nHost: {a}\r\nConnection: close\r\n\r\n").unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        assert!(
            text.to_lowercase().contains("set-cookie: mulligan_token=0123456789abcdef0123; httponly; samesite=strict"),
            "{text}"
        );
    }

    #[test]
    fn the_episode_api_answers_only_an_external_campaign_and_under_the_same_rules() {
        let sim = serve(Console::simulator("c", &info(), 1), None, &loopback(None)).unwrap();
        let (status, body) = http(sim.addr, "GET", "/v1/episodes/next", &[], "");
        assert!(status == 404 && body.contains("robot: this campaign's robot is not external"), "{status} {body}");
        let api = External::new(&info());
        let token = "0123456789abcdef0123";
        let ext = serve(Console::simulator("c", &info(), 1), Some(api), &loopback(Some(token))).unwrap();
        let a = ext.addr;
        assert_eq!(http(a, "GET", "/v1/episodes/next", &[], "").0, 401);
        let bearer = ("Authorization", "Bearer 0123456789abcdef0123");
        let (status, body) = http(a, "GET", "/v1/episodes/next", &[bearer], "");
        assert!(status == 200 && body.contains(r#""status":"waiting""#), "{status} {body}");
        let (status, body) = http(a, "POST", "/v1/episodes/1/report", &[bearer], r#"{"success":true,"duration_s":1}"#);
        assert!(status == 409 && body.contains(r#""field":"id""#), "{status} {body}");
        let (status, body) = http(a, "GET", "/v1/episodes/1/weights.bin", &[bearer], "");
        assert!(status == 404 && body.contains("actor.onnx"), "{status} {body}");
        let (status, body) = http(a, "GET", "/v1/openapi.json", &[bearer], "");
        let doc: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
        let paths: Vec<&str> =
            doc["paths"].as_object().map(|p| p.keys().map(String::as_str).collect()).unwrap_or_default();
        // Every route the router serves under /v1/ (but the description itself) is described.
        for route in ["next", "{id}/actor.onnx", "{id}/critic.onnx", "{id}/recording", "{id}/report", "{id}/abort"] {
            assert!(status == 200 && paths.contains(&format!("/v1/episodes/{route}").as_str()), "{route}: {paths:?}");
        }
        assert_eq!(http(a, "GET", "/v1/episodes/next", &[bearer, ("Host", "evil.example")], "").0, 403);
    }

    #[test]
    fn a_token_is_required_off_loopback_and_must_be_long() {
        assert!(token_for(false, None).unwrap().is_some_and(|t| t.len() == 32));
        assert_eq!(token_for(true, None).unwrap(), None);
        assert!(token_for(true, Some("short")).unwrap_err().to_string().contains("token"));
        assert!(token_for(false, Some("has spaces in it, 20")).is_err());
        assert_eq!(token_for(false, Some("0123456789abcdef")).unwrap().as_deref(), Some("0123456789abcdef"));
    }

    #[test]
    fn actions_from_another_origin_or_host_are_refused() {
        let console = Console::simulator("c", &info(), 1);
        let server = serve(console, None, &loopback(None)).unwrap();
        let a = server.addr;
        let pause = r#"{"client":1,"action":"pause"}"#;
        let (status, body) = http(a, "POST", "/api/action", &[("Origin", "http://evil.example")], pause);
        assert_eq!(status, 403, "{body}");
        assert!(body.contains("origin"), "{body}");
        // DNS rebinding: a page of another name resolving to 127.0.0.1.
        let (status, body) = http(a, "GET", "/api/state", &[("Host", "evil.example:7878")], "");
        assert_eq!(status, 403, "{body}");
        assert!(body.contains("host"), "{body}");
        // Its own origin passes these checks (and is then refused for holding no control).
        let origin = format!("http://{a}");
        let (status, body) = http(a, "POST", "/api/action", &[("Origin", &origin)], pause);
        assert_eq!(status, 403, "{body}");
        assert!(body.contains("another console"), "{body}");
        // A bad request names the field.
        let (status, body) = http(a, "POST", "/api/action", &[("Origin", &origin)], r#"{"client":1,"acton":"pause"}"#);
        assert_eq!(status, 400, "{body}");
        assert!(body.contains("acton"), "{body}");
    }

    #[test]
    fn one_console_acts_and_the_second_is_read_only_until_the_first_leaves() {
        let console = Console::simulator("c", &info(), 1);
        let (first, holds) = console.connect();
        let (second, second_holds) = console.connect();
        assert!(holds && !second_holds);
        let pause = |client| Request { client, episode: None, action: "pause".into(), stage: None, at_ms: None };
        assert_eq!(console.act(&pause(second)), Err(Refusal::NotHolder));
        assert!(console.act(&pause(first)).is_ok());
        assert!(console.view().0.paused);
        console.disconnect(first);
        assert!(console.holds(second));
        assert!(console.act(&Request { action: "resume".into(), ..pause(second) }).is_ok());
        // A read-only console (no campaign here) acts for nobody.
        let ro = Console::read_only("c", &info(), 1);
        let (c, holds) = ro.connect();
        assert!(!holds);
        assert!(ro.act(&pause(c)).is_err());
    }

    #[test]
    fn clicks_for_another_episode_or_twice_act_once() {
        let console = Console::simulator("c", &info(), 1);
        let (client, _) = console.connect();
        let req = |episode, action: &str| Request { client, episode, action: action.into(), stage: None, at_ms: None };
        console.phase(1, "evaluate", 2);
        console.setup(&EpisodeSetup {
            round: 1,
            purpose: EpisodePurpose::Evaluation,
            label: Some("method-A".into()),
            state: &[0.05],
            placement: &placement(0.05),
        });
        console.running();
        let id = console.view().0.episode.unwrap().id;
        let stale = console.act(&req(Some(id + 7), "abort")).unwrap_err();
        assert!(stale.to_string().contains("not the current one"), "{stale}");
        assert!(!console.abort_requested());
        assert!(console.act(&req(Some(id), "abort")).is_ok());
        assert!(console.act(&req(Some(id), "abort")).unwrap_err().to_string().contains("already"));
        assert!(console.abort_requested());
        // The simulator labels its own outcomes and sets its scenes up.
        assert!(console.act(&req(Some(id), "success")).unwrap_err().to_string().contains("simulator"));
        console.finished(false, None, true, 0.1);
        console.setup(&EpisodeSetup {
            round: 1,
            purpose: EpisodePurpose::Evaluation,
            label: Some("method-B".into()),
            state: &[0.05],
            placement: &placement(-0.05),
        });
        let v = console.view().0;
        let ep = v.episode.unwrap();
        assert!(ep.name.contains("method-B") && ep.id == id + 1);
        assert!(console.act(&req(Some(ep.id), "ready")).unwrap_err().to_string().contains("simulator"));
        assert!(ep.poses[0].moved && ep.changes[0].contains("moved 10.0 cm"), "{:?}", ep.changes);
        assert_eq!(v.recent.len(), 1);
        assert!(v.recent[0].aborted);
    }

    #[test]
    fn a_reconnecting_page_gets_the_current_state_over_the_websocket() {
        let console = Console::simulator("c", &info(), 2);
        let server = serve(console.clone(), None, &loopback(None)).unwrap();
        console.phase(2, "collect", 4);
        console.setup(&EpisodeSetup {
            round: 2,
            purpose: EpisodePurpose::Collection,
            label: None,
            state: &[0.0],
            placement: &placement(0.0),
        });
        console.running();
        console.tick(12, mulligan_core::episode::FrameSource::Human);
        for _ in 0..2 {
            // A WebSocket handshake by hand; the first frame is the whole current view.
            let mut s = std::net::TcpStream::connect(server.addr).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            write!(
                s,
                "GET /api/ws HTTP/1.1\r\nHost: {}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
                server.addr
            )
            .unwrap();
            let mut buf = vec![0u8; 1 << 16];
            let mut got = Vec::new();
            let deadline = Instant::now() + Duration::from_secs(5);
            while !String::from_utf8_lossy(&got).contains("\"controller\":\"operator\"") && Instant::now() < deadline {
                let n = s.read(&mut buf).unwrap_or(0);
                got.extend_from_slice(&buf[..n]);
            }
            let text = String::from_utf8_lossy(&got);
            assert!(text.starts_with("HTTP/1.1 101"), "{text}");
            assert!(text.contains("\"screen\":\"running\"") && text.contains("\"step\":12"), "{text}");
        }
    }
}
