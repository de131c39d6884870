//! `/metrics` in the Prometheus text format: HTTP requests by route and status, their latency
//! histogram, and the job queue (depth, jobs by status). Request figures are kept in memory by
//! the [`record_request`] middleware; job figures are read from the database at scrape time.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::{ApiError, AppState, Routes};

pub fn router() -> Routes {
    Routes::new().route("/metrics", get(render))
}

/// Latency histogram bucket bounds, in seconds.
const BUCKETS: [f64; 12] = [
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0,
];

#[derive(Default)]
struct Latency {
    /// Count per bucket of `BUCKETS` (not cumulative), then the overflow.
    buckets: [u64; BUCKETS.len() + 1],
    sum: f64,
    count: u64,
}

/// Request counts and latencies since start-up.
#[derive(Default)]
pub struct HttpMetrics {
    /// (method, route, status) → requests.
    requests: Mutex<BTreeMap<(String, String, u16), u64>>,
    /// (method, route) → latency.
    latency: Mutex<BTreeMap<(String, String), Latency>>,
}

impl HttpMetrics {
    pub fn record(&self, method: &str, route: &str, status: u16, seconds: f64) {
        *self
            .requests
            .lock()
            .expect("metrics lock")
            .entry((method.to_owned(), route.to_owned(), status))
            .or_default() += 1;
        let mut latency = self.latency.lock().expect("metrics lock");
        let entry = latency
            .entry((method.to_owned(), route.to_owned()))
            .or_default();
        let bucket = BUCKETS
            .iter()
            .position(|&bound| seconds <= bound)
            .unwrap_or(BUCKETS.len());
        entry.buckets[bucket] += 1;
        entry.sum += seconds;
        entry.count += 1;
    }

    fn write(&self, out: &mut String) {
        out.push_str(
            "# HELP hausr_http_requests_total HTTP requests answered, by route and status.\n",
        );
        out.push_str("# TYPE hausr_http_requests_total counter\n");
        for ((method, route, status), count) in self.requests.lock().expect("metrics lock").iter() {
            let _ = writeln!(
                out,
                "hausr_http_requests_total{{method=\"{}\",route=\"{}\",status=\"{status}\"}} {count}",
                escape(method),
                escape(route)
            );
        }
        out.push_str("# HELP hausr_http_request_duration_seconds Time to answer HTTP requests (to the response head).\n");
        out.push_str("# TYPE hausr_http_request_duration_seconds histogram\n");
        for ((method, route), latency) in self.latency.lock().expect("metrics lock").iter() {
            let labels = format!("method=\"{}\",route=\"{}\"", escape(method), escape(route));
            let mut cumulative = 0;
            for (bound, count) in BUCKETS.iter().zip(&latency.buckets) {
                cumulative += count;
                let _ = writeln!(out, "hausr_http_request_duration_seconds_bucket{{{labels},le=\"{bound}\"}} {cumulative}");
            }
            let _ = writeln!(
                out,
                "hausr_http_request_duration_seconds_bucket{{{labels},le=\"+Inf\"}} {}",
                latency.count
            );
            let _ = writeln!(
                out,
                "hausr_http_request_duration_seconds_sum{{{labels}}} {}",
                latency.sum
            );
            let _ = writeln!(
                out,
                "hausr_http_request_duration_seconds_count{{{labels}}} {}",
                latency.count
            );
        }
    }
}

/// Label values may hold any text; these three characters must be escaped.
fn escape(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Middleware: counts and times every request under its route template (so ids do not make
/// one series per resource).
pub async fn record_request(
    State(state): State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |path| path.as_str().to_owned());
    let method = request.method().as_str().to_owned();
    let started = Instant::now();
    let response = next.run(request).await;
    state.http_metrics.record(
        &method,
        &route,
        response.status().as_u16(),
        started.elapsed().as_secs_f64(),
    );
    response
}

async fn render(State(state): State<AppState>) -> Result<Response, ApiError> {
    let mut out = String::new();
    out.push_str("# HELP hausr_process What this process is: its role (serve: API and jobs, api: API and /act only, worker: jobs only), database, and where its files live (local: the data dir alone; s3 or file: an object store).\n# TYPE hausr_process gauge\n");
    let _ = writeln!(
        out,
        "hausr_process{{role=\"{}\",database=\"{}\",files=\"{}\"}} 1",
        state.settings.role,
        state.store.backend().name(),
        state.store.objects().map_or("local", |o| o.scheme())
    );
    state.http_metrics.write(&mut out);
    let counts = state.store.job_counts().await?;
    out.push_str("# HELP hausr_jobs Jobs in the database, by status.\n# TYPE hausr_jobs gauge\n");
    for (status, count) in &counts {
        let _ = writeln!(out, "hausr_jobs{{status=\"{}\"}} {count}", status.name());
    }
    let queued = counts
        .iter()
        .find(|(status, _)| *status == crate::store::jobs::JobStatus::Queued)
        .map_or(0, |(_, n)| *n);
    out.push_str("# HELP hausr_job_queue_depth Jobs waiting for a worker.\n# TYPE hausr_job_queue_depth gauge\n");
    let _ = writeln!(out, "hausr_job_queue_depth {queued}");
    out.push_str("# HELP hausr_jobs_running_here Jobs running in this process.\n# TYPE hausr_jobs_running_here gauge\n");
    let _ = writeln!(
        out,
        "hausr_jobs_running_here {}",
        state.jobs.running_count()
    );
    out.push_str("# HELP hausr_workers Job workers in this process.\n# TYPE hausr_workers gauge\n");
    let _ = writeln!(out, "hausr_workers {}", state.settings.workers);
    state.inference.write_metrics(&mut out);
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        out,
    )
        .into_response())
}
