//! `lodestar serve`: a long-lived planning service. Maps and models load once, by name; plan
//! queries arrive as JSON over HTTP and are answered concurrently by a pool of workers the size
//! of the machine's cores. `GET /health` and `GET /metrics` (Prometheus' text format) beside.

use crate::exit::bad_input;
use anyhow::Context;
use axum::Router;
use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use clap::Args;
use lodestar_gan::RegionPredictor;
use lodestar_planner::{
    Arrival, CollisionChecker, PointPlanner, PointQuery, QUERY_WORK, RegionCells, RrtOptions, RrtStarOptions, Sampler,
    default_range, plan_point,
};
use lodestar_world::rng::stream;
use lodestar_world::{Components, Grid, PngImport, Point, load_map};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

mod car;

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on (port 0: any free port; the chosen address is printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// A map to serve as NAME=FILE (.png, .map or .yaml); repeat for more.
    #[arg(long = "map", value_name = "NAME=FILE")]
    maps: Vec<String>,
    /// Serve every map file (.png, .map, .yaml) of a folder, named by its file stem.
    #[arg(long)]
    maps_dir: Option<PathBuf>,
    /// A checkpoint to serve as NAME=DIR; repeat for more.
    #[arg(long = "model", value_name = "NAME=DIR")]
    models: Vec<String>,
    /// Queries planned at once (default: the machine's cores); more wait their turn.
    #[arg(long)]
    workers: Option<usize>,
    /// Longest planning time a query may ask for, in seconds; also how long a query may wait for
    /// a worker before the answer is 503.
    #[arg(long, default_value_t = 10.0)]
    max_time: f64,
    /// Largest request body in bytes.
    #[arg(long, default_value_t = 65_536)]
    max_body: usize,
    /// Largest map served, in cells (width × height).
    #[arg(long, default_value_t = 16_777_216)]
    max_map_cells: u64,
    /// PNG map threshold: pixels darker than this are obstacles.
    #[arg(long, default_value_t = 128)]
    threshold: u8,
}

/// A map loaded once: its grid, collision checker and connected components.
struct ServedMap {
    grid: Grid,
    checker: CollisionChecker,
    components: Components,
}

/// Request counters and a latency histogram, in Prometheus' text format.
#[derive(Default)]
struct Metrics {
    /// By status code.
    requests: std::sync::Mutex<BTreeMap<u16, u64>>,
    in_flight: AtomicU64,
    /// Cumulative counts per bucket of [`BUCKETS`], then +Inf.
    latency_buckets: [AtomicU64; BUCKETS.len() + 1],
    latency_sum_micros: AtomicU64,
    predictions: AtomicU64,
    fell_back: AtomicU64,
}

/// Histogram bounds in seconds.
const BUCKETS: [f64; 10] = [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0, 5.0];

impl Metrics {
    fn observe(&self, status: StatusCode, seconds: f64) {
        *self.requests.lock().expect("metrics lock").entry(status.as_u16()).or_default() += 1;
        let at = BUCKETS.iter().position(|&b| seconds <= b).unwrap_or(BUCKETS.len());
        self.latency_buckets[at].fetch_add(1, Ordering::Relaxed);
        self.latency_sum_micros.fetch_add((seconds * 1e6) as u64, Ordering::Relaxed);
    }

    fn render(&self, maps: usize, models: usize, workers: usize) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let _ = writeln!(out, "# HELP lodestar_requests_total Plan requests answered, by HTTP status.");
        let _ = writeln!(out, "# TYPE lodestar_requests_total counter");
        for (code, n) in self.requests.lock().expect("metrics lock").iter() {
            let _ = writeln!(out, "lodestar_requests_total{{status=\"{code}\"}} {n}");
        }
        let _ = writeln!(out, "# HELP lodestar_plan_seconds Time to answer a plan request, queueing included.");
        let _ = writeln!(out, "# TYPE lodestar_plan_seconds histogram");
        let mut cumulative = 0;
        for (i, b) in BUCKETS.iter().enumerate() {
            cumulative += self.latency_buckets[i].load(Ordering::Relaxed);
            let _ = writeln!(out, "lodestar_plan_seconds_bucket{{le=\"{b}\"}} {cumulative}");
        }
        cumulative += self.latency_buckets[BUCKETS.len()].load(Ordering::Relaxed);
        let _ = writeln!(out, "lodestar_plan_seconds_bucket{{le=\"+Inf\"}} {cumulative}");
        let sum = self.latency_sum_micros.load(Ordering::Relaxed) as f64 / 1e6;
        let _ = writeln!(out, "lodestar_plan_seconds_sum {sum}");
        let _ = writeln!(out, "lodestar_plan_seconds_count {cumulative}");
        let gauges = [
            ("lodestar_in_flight", "Plan requests being answered or waiting.", self.in_flight.load(Ordering::Relaxed)),
            ("lodestar_workers", "Queries planned at once.", workers as u64),
            ("lodestar_maps_loaded", "Maps served.", maps as u64),
            ("lodestar_models_loaded", "Models served.", models as u64),
        ];
        for (name, help, v) in gauges {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} gauge\n{name} {v}");
        }
        let counters = [
            ("lodestar_predictions_total", "Regions predicted.", &self.predictions),
            ("lodestar_exact_fell_back_total", "Exact queries handed to Informed RRT*.", &self.fell_back),
        ];
        for (name, help, v) in counters {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} counter\n{name} {}", v.load(Ordering::Relaxed));
        }
        out
    }
}

struct Service {
    maps: BTreeMap<String, ServedMap>,
    models: BTreeMap<String, Arc<RegionPredictor>>,
    workers: usize,
    permits: tokio::sync::Semaphore,
    max_time: f64,
    max_body: usize,
    metrics: Metrics,
}

/// A plan request. Unknown fields are refused, so a misspelt option is not silently ignored.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanRequest {
    map: String,
    /// `[x, y]`, or `[x, y, θ]` for a car (θ in radians).
    start: Vec<f64>,
    goal: Vec<f64>,
    /// A car-like robot (footprint, reference, turning radius, motion; fields left out take
    /// `lodestar plan --robot car`'s defaults): the query plans in SE(2).
    #[serde(default)]
    robot: Option<lodestar_planner::car::Car>,
    /// Default: heuristic-informed-rrt-star with a model, exact without; for a car,
    /// hybrid-informed.
    #[serde(default)]
    planner: Option<String>,
    #[serde(default)]
    model: Option<String>,
    /// Seconds the RRT* planners improve the path for.
    #[serde(default = "default_time")]
    time: f64,
    #[serde(default)]
    seed: u64,
    #[serde(default)]
    target_cost: Option<f64>,
    #[serde(default)]
    max_iterations: Option<u32>,
    #[serde(default = "default_mu")]
    mu: f64,
}

fn default_time() -> f64 {
    0.25
}

fn default_mu() -> f64 {
    0.1
}

/// A refused request: its status and a message naming the field.
struct Refusal(StatusCode, String);

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        (self.0, axum::Json(serde_json::json!({ "error": self.1 }))).into_response()
    }
}

fn bad(message: impl Into<String>) -> Refusal {
    Refusal(StatusCode::BAD_REQUEST, message.into())
}

pub fn run(a: ServeArgs) -> anyhow::Result<()> {
    if !(a.max_time > 0.0 && a.max_time <= 3600.0) {
        return Err(bad_input("--max-time must be positive seconds, at most 3600"));
    }
    let mut named: Vec<(String, PathBuf)> = Vec::new();
    for m in &a.maps {
        let (name, file) = m
            .split_once('=')
            .filter(|(n, f)| !n.is_empty() && !f.is_empty())
            .ok_or_else(|| bad_input(format!("--map {m:?}: expected NAME=FILE")))?;
        named.push((name.to_owned(), PathBuf::from(file)));
    }
    if let Some(dir) = &a.maps_dir {
        let entries = std::fs::read_dir(dir).map_err(|e| bad_input(format!("--maps-dir {}: {e}", dir.display())))?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "png" || x == "map" || x == "yaml"))
            .collect();
        files.sort();
        for f in files {
            let stem = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            named.push((stem, f));
        }
    }
    if named.is_empty() {
        return Err(bad_input("nothing to serve: give --map NAME=FILE or --maps-dir DIR"));
    }
    let mut maps = BTreeMap::new();
    for (name, file) in named {
        let grid = load_map(&file, PngImport { threshold: a.threshold })?;
        let cells = grid.width() as u64 * grid.height() as u64;
        if cells > a.max_map_cells {
            return Err(bad_input(format!(
                "{}: {}×{} = {cells} cells, more than --max-map-cells {}",
                file.display(),
                grid.width(),
                grid.height(),
                a.max_map_cells
            )));
        }
        let checker = CollisionChecker::new(&grid);
        let components = grid.components();
        if maps.insert(name.clone(), ServedMap { grid, checker, components }).is_some() {
            return Err(bad_input(format!("two maps are named {name:?}")));
        }
    }
    let mut models = BTreeMap::new();
    for m in &a.models {
        let (name, location) = m
            .split_once('=')
            .filter(|(n, f)| !n.is_empty() && !f.is_empty())
            .ok_or_else(|| bad_input(format!("--model {m:?}: expected NAME=DIR")))?;
        let source = super::open_checkpoint(location)?;
        let predictor = RegionPredictor::load(&source.dir)?;
        models.insert(name.to_owned(), Arc::new(predictor));
    }
    let workers =
        a.workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).clamp(1, 1024);
    let service = Arc::new(Service {
        maps,
        models,
        workers,
        permits: tokio::sync::Semaphore::new(workers),
        max_time: a.max_time,
        max_body: a.max_body,
        metrics: Metrics::default(),
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(workers + 2)
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let listener =
            tokio::net::TcpListener::bind(a.listen).await.with_context(|| format!("binding {}", a.listen))?;
        let local = listener.local_addr()?;
        let app = Router::new()
            .route("/v1/plan", post(plan))
            .route("/health", get(health))
            .route("/metrics", get(metrics))
            .with_state(service.clone());
        println!(
            "listening on http://{local} ({} maps, {} models, {workers} workers)",
            service.maps.len(),
            service.models.len()
        );
        std::io::stdout().flush()?;
        tracing::info!(%local, maps = service.maps.len(), models = service.models.len(), workers, "serving");
        axum::serve(listener, app).with_graceful_shutdown(shutdown()).await?;
        tracing::info!("stopped");
        anyhow::Ok(())
    })
}

async fn shutdown() {
    let interrupt = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(s) => s,
            Err(_) => return std::future::pending().await,
        };
        tokio::select! { _ = interrupt => {}, _ = term.recv() => {} }
    }
    #[cfg(not(unix))]
    let _ = interrupt.await;
}

async fn health(State(s): State<Arc<Service>>) -> impl IntoResponse {
    axum::Json(serde_json::json!({
        "status": "ok",
        "maps": s.maps.keys().collect::<Vec<_>>(),
        "models": s.models.keys().collect::<Vec<_>>(),
        "workers": s.workers,
    }))
}

async fn metrics(State(s): State<Arc<Service>>) -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s.metrics.render(s.maps.len(), s.models.len(), s.workers))
}

async fn plan(State(s): State<Arc<Service>>, headers: HeaderMap, body: Body) -> Response {
    let clock = Instant::now();
    s.metrics.in_flight.fetch_add(1, Ordering::Relaxed);
    let answer = match read_body(&s, &headers, body).await {
        Ok(bytes) => answer(&s, bytes, clock).await,
        Err(r) => Err(r),
    };
    s.metrics.in_flight.fetch_sub(1, Ordering::Relaxed);
    let response = match answer {
        Ok(doc) => axum::Json(doc).into_response(),
        Err(r) => r.into_response(),
    };
    s.metrics.observe(response.status(), clock.elapsed().as_secs_f64());
    response
}

/// The body, refused (413) past `--max-body`: by its declared length before reading a byte, or
/// as it arrives.
async fn read_body(s: &Service, headers: &HeaderMap, body: Body) -> Result<Bytes, Refusal> {
    let too_large = || {
        Refusal(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("the request body is larger than --max-body {} bytes", s.max_body),
        )
    };
    let declared = headers.get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    if declared.is_some_and(|n| n > s.max_body as u64) {
        return Err(too_large());
    }
    axum::body::to_bytes(body, s.max_body).await.map_err(|_| too_large())
}

async fn answer(s: &Arc<Service>, body: Bytes, clock: Instant) -> Result<serde_json::Value, Refusal> {
    let req: PlanRequest =
        serde_json::from_slice(&body).map_err(|e| bad(format!("the request body is not a plan request: {e}")))?;
    let query = match req.robot {
        Some(robot) => Query::Car(Box::new(car::CarChecked::of(s, req, robot)?)),
        None => Query::Point(Box::new(Checked::of(s, req)?)),
    };
    let wait = Duration::from_secs_f64(s.max_time);
    let permit = tokio::time::timeout(wait, s.permits.acquire())
        .await
        .map_err(|_| {
            Refusal(StatusCode::SERVICE_UNAVAILABLE, format!("every worker stayed busy for {} s", s.max_time))
        })?
        .map_err(|_| Refusal(StatusCode::SERVICE_UNAVAILABLE, "the service is stopping".into()))?;
    let service = s.clone();
    let queued = clock.elapsed().as_secs_f64();
    let done = tokio::task::spawn_blocking(move || query.plan(&service)).await;
    drop(permit);
    match done {
        Ok(mut doc) => {
            doc["queued_seconds"] = queued.into();
            doc["total_seconds"] = clock.elapsed().as_secs_f64().into();
            Ok(doc)
        }
        Err(e) => {
            tracing::error!("a plan request failed: {e}");
            Err(Refusal(StatusCode::INTERNAL_SERVER_ERROR, "the planner failed on this request".into()))
        }
    }
}

/// A checked query of either robot.
enum Query {
    Point(Box<Checked>),
    Car(Box<car::CarChecked>),
}

impl Query {
    fn plan(self, s: &Service) -> serde_json::Value {
        match self {
            Self::Point(q) => q.plan(s),
            Self::Car(q) => q.plan(s),
        }
    }
}

/// `[x, y]` of a point query's `field`, or a refusal that says a car's pose needs `robot`.
fn xy(field: &str, v: &[f64]) -> Result<[f64; 2], Refusal> {
    match *v {
        [x, y] => Ok([x, y]),
        [..] => Err(bad(format!(
            "`{field}`: a point robot takes [x, y], got {} numbers; a car's [x, y, θ] needs `robot`",
            v.len()
        ))),
    }
}

/// The map and model a request names, or a 404 that lists what is served.
fn served<'a>(s: &'a Service, r: &PlanRequest) -> Result<(&'a ServedMap, Option<Arc<RegionPredictor>>), Refusal> {
    let not_served = |field: &str, name: &str, served: Vec<&String>| {
        let served: Vec<&str> = served.into_iter().map(String::as_str).collect();
        let served = if served.is_empty() { "none".to_owned() } else { served.join(", ") };
        Refusal(StatusCode::NOT_FOUND, format!("`{field}`: {name:?} is not served (served: {served})"))
    };
    let map = s.maps.get(&r.map).ok_or_else(|| not_served("map", &r.map, s.maps.keys().collect()))?;
    let model = match &r.model {
        None => None,
        Some(name) => {
            Some(s.models.get(name).cloned().ok_or_else(|| not_served("model", name, s.models.keys().collect()))?)
        }
    };
    Ok((map, model))
}

/// The checks of `time` and `mu` both robots share.
fn check_budget(s: &Service, r: &PlanRequest) -> Result<(), Refusal> {
    if !(r.time > 0.0 && r.time <= s.max_time) {
        return Err(bad(format!("`time`: {} is not in (0, {}] seconds", r.time, s.max_time)));
    }
    if !(0.0..=1.0).contains(&r.mu) {
        return Err(bad(format!("`mu`: {} is not a probability in [0, 1]", r.mu)));
    }
    if r.target_cost.is_some_and(|c| !(c > 0.0 && c.is_finite())) {
        return Err(bad("`target_cost`: expected a positive path length in cells"));
    }
    Ok(())
}

/// A request whose every field was checked against the maps and models served.
struct Checked {
    map: String,
    model_name: Option<String>,
    model: Option<Arc<RegionPredictor>>,
    planner: PointPlanner,
    start: Point,
    goal: Point,
    time: f64,
    seed: u64,
    target_cost: Option<f64>,
    max_iterations: u32,
    mu: f64,
}

impl Checked {
    fn of(s: &Service, r: PlanRequest) -> Result<Self, Refusal> {
        let (map, model) = served(s, &r)?;
        if model.as_ref().is_some_and(|m| m.conditioning == lodestar_gan::Conditioning::Pose) {
            return Err(bad("`model`: a car's model (pose-conditioned): give `robot` and [x, y, θ] poses"));
        }
        let planner = match &r.planner {
            None if model.is_some() => PointPlanner::HeuristicInformedRrtStar,
            None => PointPlanner::Exact,
            Some(name) => PointPlanner::from_name(name).ok_or_else(|| {
                let names: Vec<&str> = PointPlanner::ALL.iter().map(|p| p.name()).collect();
                bad(format!("`planner`: {name:?} is not one of {}", names.join(", ")))
            })?,
        };
        if planner.heuristic() && model.is_none() {
            return Err(bad(format!("`planner` {} needs a `model` to predict its region", planner.name())));
        }
        if planner == PointPlanner::Exact && model.is_some() {
            return Err(bad("`planner` exact takes no `model`: drop it, or ask for heuristic-informed-rrt-star"));
        }
        let (grid, checker) = (&map.grid, &map.checker);
        let point = |field: &str, [x, y]: [f64; 2]| -> Result<Point, Refusal> {
            let p = Point::new(x, y);
            if !(x.is_finite() && y.is_finite() && grid.contains(p)) {
                return Err(bad(format!(
                    "`{field}`: [{x}, {y}] is off the map {:?} ({}×{} cells)",
                    r.map,
                    grid.width(),
                    grid.height()
                )));
            }
            if !checker.point_free(p) {
                return Err(bad(format!("`{field}`: [{x}, {y}] is inside an obstacle of {:?}", r.map)));
            }
            Ok(p)
        };
        let (start, goal) = (point("start", xy("start", &r.start)?)?, point("goal", xy("goal", &r.goal)?)?);
        if !map.components.connected(start, goal) {
            return Err(Refusal(
                StatusCode::UNPROCESSABLE_ENTITY,
                format!("`goal`: no free path joins it to the `start` on {:?}", r.map),
            ));
        }
        check_budget(s, &r)?;
        let max_iterations = r.max_iterations.unwrap_or(10_000_000);
        if max_iterations == 0 || max_iterations > 10_000_000 {
            return Err(bad(format!("`max_iterations`: {max_iterations} is not in 1..=10000000")));
        }
        Ok(Self {
            map: r.map,
            model_name: r.model,
            model,
            planner,
            start,
            goal,
            time: r.time,
            seed: r.seed,
            target_cost: r.target_cost,
            max_iterations,
            mu: r.mu,
        })
    }

    /// Plans on a worker thread; a guided query predicts on a second thread meanwhile.
    fn plan(self, s: &Service) -> serde_json::Value {
        let map = &s.maps[&self.map];
        let (grid, checker) = (&map.grid, &map.checker);
        let opts = RrtOptions {
            step: default_range(grid.width(), grid.height()),
            max_iterations: self.max_iterations,
            ..RrtOptions::default()
        };
        let star = RrtStarOptions {
            stop_at_cost: self.target_cost,
            time_limit: Some(self.time),
            unsolved_time_limit: Some(s.max_time),
            widen_on_stall: self.planner == PointPlanner::HeuristicInformedRrtStar,
            ..RrtStarOptions::default()
        };
        let query = PointQuery {
            start: self.start,
            goal: self.goal,
            planner: self.planner,
            opts,
            star,
            sampler: Sampler::Uniform,
            exact_work: QUERY_WORK,
            keep_tree: false,
        };
        let mut rng = stream(self.seed, &[]);
        let cell: OnceLock<RegionCells> = OnceLock::new();
        let mut predict_seconds = None;
        let plan = match (&self.model, self.planner.heuristic()) {
            (Some(model), true) => std::thread::scope(|scope| {
                let predicting = scope.spawn(|| {
                    let clock = Instant::now();
                    let region = model.predict(grid, self.start, self.goal, self.seed)?;
                    let _ = cell.set(RegionCells::new(region.cells, grid.width(), self.start, self.goal));
                    candle_core::Result::Ok(clock.elapsed().as_secs_f64())
                });
                let sampler = Sampler::Late { arrival: Arrival::Signal(&cell), mu: self.mu };
                let plan = plan_point(checker, &PointQuery { sampler, ..query }, &mut rng);
                match predicting.join() {
                    Ok(Ok(seconds)) => predict_seconds = Some(seconds),
                    Ok(Err(e)) => tracing::warn!("the prediction failed; the query was planned uniformly: {e}"),
                    Err(_) => tracing::warn!("the prediction panicked; the query was planned uniformly"),
                }
                plan
            }),
            _ => plan_point(checker, &query, &mut rng),
        };
        if predict_seconds.is_some() {
            s.metrics.predictions.fetch_add(1, Ordering::Relaxed);
        }
        if plan.fell_back.is_some() {
            s.metrics.fell_back.fetch_add(1, Ordering::Relaxed);
        }
        let r = &plan.result;
        serde_json::json!({
            "found": r.path.is_some(),
            "path": r.path.as_ref().map(|p| p.iter().map(|q| [q.x, q.y]).collect::<Vec<_>>()),
            "cost": r.cost,
            "planner": plan.used.name(),
            "requested_planner": self.planner.name(),
            "fell_back": plan.fell_back,
            "model": self.model_name,
            "predict_seconds": predict_seconds,
            "plan_seconds": r.seconds,
            "region_arrived_iteration": r.region_arrived.map(|a| a.0),
            "iterations": r.iterations,
            "nodes": r.nodes,
        })
    }
}
