//! The HTTP API (axum). [`app`] builds the whole router from one router per resource, so tests
//! can drive it in-process; [`crate::server`] binds it.
//!
//! Every failure is an [`ApiError`] answered as `application/problem+json`. Around the routes:
//! request metrics, a request timeout, the upload size limit, tracing, `Idempotency-Key` on
//! the routes that create something ([`idempotency`]), and (when a token is
//! configured) bearer-token authentication on every route but `/healthz`. Static files (the
//! web page) are served at `/` for paths no route takes; they are public, since they hold no
//! data and a browser cannot attach a token to a page load.

pub mod act;
pub mod aliases;
mod auth;
mod captures;
pub mod checkpoints;
mod error;
pub mod extract;
pub mod goals;
pub mod health;
mod idempotency;
pub mod images;
pub mod jobs;
pub mod metrics;
mod oversized;
pub mod presets;
pub mod scenes;
mod timeout;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::DefaultBodyLimit;
use axum::handler::HandlerWithoutStateExt;
use axum::http::Uri;
use axum::middleware;
use axum::routing::MethodRouter;
use axum::Router;
use tokio::sync::watch;
use tower_http::services::ServeDir;
use tower_http::trace::TraceLayer;

pub use error::{problem_type, ApiError, PROBLEM_JSON};
use metrics::HttpMetrics;

use crate::infer::InferenceService;
use crate::jobs::submit::SubmitDefaults;
use crate::jobs::JobQueue;
use crate::scene_cache::SceneCache;
use crate::store::Store;

/// Choices of the API that the server's configuration makes.
#[derive(Debug, Clone)]
pub struct ApiSettings {
    /// When set, every route but `/healthz` needs `Authorization: Bearer <token>`.
    pub api_token: Option<String>,
    /// Largest request body (scene uploads, goal images).
    pub max_upload_bytes: u64,
    pub request_timeout: Duration,
    /// Largest mean difference (0..255) at which a goal image still matches a view.
    pub goal_match_max_distance: f32,
    /// Served at `/`; `None` serves no files.
    pub static_dir: Option<PathBuf>,
    /// Where this process's workers write the jobs' TensorBoard runs (`GET /jobs/{id}/tensorboard`).
    pub tensorboard_dir: Option<PathBuf>,
    pub submit: SubmitDefaults,
    /// Workers in the pool (reported by `/healthz`).
    pub workers: usize,
    /// What this process is, as `/metrics` reports it: `serve` (API and jobs), `api` (API and
    /// `/act` only) or `worker` (jobs only).
    pub role: &'static str,
    /// A worker process serves `/healthz` and `/metrics` only.
    pub jobs_only: bool,
}

impl Default for ApiSettings {
    fn default() -> Self {
        ApiSettings {
            api_token: None,
            max_upload_bytes: 512 << 20,
            request_timeout: Duration::from_secs(120),
            goal_match_max_distance: 10.0,
            static_dir: None,
            tensorboard_dir: None,
            submit: SubmitDefaults::default(),
            workers: 0,
            role: "api",
            jobs_only: false,
        }
    }
}

/// What every handler can reach. Cheap to clone; a new shared service is one more field.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub scenes: SceneCache,
    pub jobs: JobQueue,
    pub http_metrics: Arc<HttpMetrics>,
    pub settings: Arc<ApiSettings>,
    /// Turns `true` when the server shuts down: long-lived responses (event streams) end.
    pub shutdown: watch::Receiver<bool>,
    /// The `/act` model servers.
    pub inference: Arc<InferenceService>,
}

/// A router together with the paths it serves, so the set of routes can be listed (the
/// OpenAPI test checks every one is documented).
pub struct Routes {
    router: Router<AppState>,
    paths: Vec<&'static str>,
}

impl Routes {
    pub fn new() -> Routes {
        Routes {
            router: Router::new(),
            paths: Vec::new(),
        }
    }

    pub fn route(mut self, path: &'static str, methods: MethodRouter<AppState>) -> Routes {
        self.paths.push(path);
        self.router = self.router.route(path, methods);
        self
    }

    pub fn merge(mut self, other: Routes) -> Routes {
        self.paths.extend(other.paths);
        self.router = self.router.merge(other.router);
        self
    }
}

impl Default for Routes {
    fn default() -> Self {
        Routes::new()
    }
}

/// Routes that need the token when one is configured.
fn protected_routes() -> Routes {
    scenes::router()
        .merge(goals::router())
        .merge(jobs::router())
        .merge(presets::router())
        .merge(checkpoints::router())
        .merge(metrics::router())
        .merge(act::router())
        .merge(aliases::router())
}

/// Every path the API serves (static files aside), in OpenAPI's `{param}` form.
pub fn route_paths() -> Vec<&'static str> {
    let mut paths = protected_routes().merge(health::router()).paths;
    paths.sort_unstable();
    paths
}

/// The whole application.
pub fn app(state: AppState) -> Router {
    let settings = state.settings.clone();
    let routes = if settings.jobs_only {
        metrics::router()
    } else {
        protected_routes()
    };
    // The token is checked first: a key's answer is replayed only to a client that may see it.
    let protected = routes
        .router
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            idempotency::replay_or_run,
        ))
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ));
    let mut router = protected
        .merge(health::router().router)
        .method_not_allowed_fallback(method_not_allowed);
    router = match &settings.static_dir {
        Some(dir) => {
            router.fallback_service(ServeDir::new(dir).not_found_service(not_found.into_service()))
        }
        None => router.fallback(not_found),
    };
    router
        .layer(middleware::from_fn_with_state(
            settings.request_timeout,
            timeout::limit_time,
        ))
        .layer(middleware::from_fn_with_state(
            settings.max_upload_bytes,
            oversized::refuse_oversized,
        ))
        // Outside the timeout, so timed-out requests are counted too.
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::record_request,
        ))
        .layer(DefaultBodyLimit::max(
            usize::try_from(settings.max_upload_bytes).unwrap_or(usize::MAX),
        ))
        .layer(TraceLayer::new_for_http())
        .with_state(state)
}

async fn not_found(uri: Uri) -> ApiError {
    ApiError::NotFound(format!("nothing is served at {}", uri.path()))
}

async fn method_not_allowed(method: axum::http::Method, uri: Uri) -> ApiError {
    ApiError::MethodNotAllowed(format!("{} does not accept {method}", uri.path()))
}
