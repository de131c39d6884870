//! Capture uploads to `POST /scenes`: an archive holding a walk-through capture (not a native
//! `scene.json`) is kept and answered `202 Accepted` with a `capture` job, whose config is the
//! [`BuildOptions`] given as query parameters. Whatever can be known before the build is
//! checked before the `202` ([`capture::check_before_build`]), with every option named as
//! its query parameter.

use axum::body::Bytes;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde_json::{Map, Value};

use super::error::{join_error, scene_upload_error};
use super::{ApiError, AppState};
use crate::scene::capture::{self, BuildOptions, Files};
use crate::store::Id;

/// What an archive that is neither a scene nor a capture was looked through for.
pub const LOOKED_FOR: &str = "a native scene (scene.json at the root or under one folder) or a \
     capture: nerfstudio's transforms.json, a COLMAP model (sparse/…/images.txt or images.bin) \
     or an odometry log (poses.csv)";

/// The build options a capture upload's query parameters give (each parameter once; every
/// one optional). An unknown parameter or a value that does not parse or is out of range is
/// `400`, naming it.
pub fn options_from_query(pairs: &[(String, String)]) -> Result<BuildOptions, ApiError> {
    let mut fields = Map::new();
    for (key, text) in pairs {
        if fields.contains_key(key) {
            return Err(bad(format!(
                "query parameter '{key}' is given more than once"
            )));
        }
        fields.insert(key.clone(), query_value(key, text)?);
    }
    let options: BuildOptions =
        serde_path_to_error::deserialize(Value::Object(fields)).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            if path == "." {
                bad(format!("query parameters: {inner}"))
            } else {
                bad(format!("query parameter '{path}': {inner}"))
            }
        })?;
    check_options(&options)?;
    Ok(options)
}

/// A query parameter's text as the JSON value its field takes: text for `name` and
/// `connect`, `x,z` for `grid_origin`, a number for the rest.
fn query_value(key: &str, text: &str) -> Result<Value, ApiError> {
    match key {
        "name" | "connect" => Ok(Value::String(text.to_owned())),
        "grid_origin" => {
            let parts: Vec<&str> = text.split(',').collect();
            match parts.as_slice() {
                [x, z] => Ok(Value::Array(vec![number(key, x)?, number(key, z)?])),
                _ => Err(bad(format!(
                    "query parameter 'grid_origin': '{text}' is not two numbers 'x,z' (metres)"
                ))),
            }
        }
        _ => number(key, text),
    }
}

fn number(key: &str, text: &str) -> Result<Value, ApiError> {
    let text = text.trim();
    if let Ok(n) = text.parse::<u64>() {
        return Ok(Value::from(n));
    }
    text.parse::<f64>()
        .ok()
        .and_then(serde_json::Number::from_f64)
        .map(Value::Number)
        .ok_or_else(|| {
            bad(format!(
                "query parameter '{key}': '{text}' is not a finite number"
            ))
        })
}

fn bad(detail: String) -> ApiError {
    ApiError::BadRequest(detail)
}

/// The ranges the options must lie in.
fn check_options(o: &BuildOptions) -> Result<(), ApiError> {
    o.check()
        .map_err(|(key, reason)| bad(format!("query parameter '{key}': {reason}")))
}

/// The upload's name without its archive extension: the scene's default name.
pub fn default_name(filename: Option<&str>) -> Option<String> {
    let name = filename?.rsplit(['/', '\\']).next()?;
    let stem = [".tar.gz", ".tgz", ".zip"]
        .iter()
        .find_map(|ext| {
            name.len()
                .checked_sub(ext.len())
                .filter(|&at| name.is_char_boundary(at) && name[at..].eq_ignore_ascii_case(ext))
                .map(|at| &name[..at])
        })
        .unwrap_or(name);
    (!stem.trim().is_empty()).then(|| stem.to_owned())
}

/// Keeps the upload and queues its capture job: `202` with the job, `Location: /jobs/{id}`.
/// When queuing fails the upload is removed.
pub async fn queue_capture(
    state: &AppState,
    files: Files,
    mut options: BuildOptions,
    filename: Option<&str>,
    bytes: Bytes,
) -> Result<Response, ApiError> {
    if options.name.is_none() {
        options.name = default_name(filename);
    }
    let source = filename.unwrap_or("upload").to_owned();
    let (checked, file_count) = (options.clone(), files.len());
    // Reading checks every row, camera and image header: cheap beside the build, and what
    // it refuses would fail the job anyway, only later and with no one watching.
    let layout =
        tokio::task::spawn_blocking(move || capture::check_before_build(&source, &files, &checked))
            .await
            .map_err(join_error)?
            .map_err(scene_upload_error)?;
    let config = serde_json::to_value(&options).map_err(ApiError::internal)?;
    let id = Id::new();
    state.store.put_capture_upload(id, bytes).await?;
    let record = match state.jobs.submit_capture(id, &config).await {
        Ok(record) => record,
        Err(e) => {
            state.store.remove_capture_upload(id).await;
            return Err(e.into());
        }
    };
    tracing::info!(job = %record.id, layout = layout.name(), files = file_count, "capture queued");
    let location = format!("/jobs/{}", record.id);
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(record),
    )
        .into_response())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(query: &[(&str, &str)]) -> Vec<(String, String)> {
        query
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    fn refused(query: &[(&str, &str)]) -> String {
        match options_from_query(&pairs(query)) {
            Err(ApiError::BadRequest(detail)) => detail,
            other => panic!("{query:?}: expected 400, got {other:?}"),
        }
    }

    #[test]
    fn query_parameters_become_build_options() {
        let options = options_from_query(&pairs(&[
            ("grid", "0.5"),
            ("meters_per_unit", "0.37"),
            ("camera_height", "1.1"),
            ("fov", "90"),
            ("connect", "walked"),
            ("name", "flat"),
            ("grid_origin", "1.5,-2"),
            ("width", "64"),
        ]))
        .unwrap();
        assert_eq!(options.grid, 0.5);
        assert_eq!(options.meters_per_unit, Some(0.37));
        assert_eq!(options.fov, Some(90.0));
        assert_eq!(options.connect, crate::scene::capture::Connect::Walked);
        assert_eq!(options.grid_origin, Some([1.5, -2.0]));
        assert_eq!(options.width, 64);
        assert_eq!(options.name.as_deref(), Some("flat"));
        assert_eq!(options_from_query(&[]).unwrap(), BuildOptions::default());
    }

    #[test]
    fn bad_query_parameters_are_named() {
        assert!(refused(&[("colour", "red")]).contains("colour"));
        assert!(refused(&[("grid", "big")]).contains("'grid'"));
        assert!(refused(&[("grid", "NaN")]).contains("'grid'"));
        assert!(refused(&[("grid", "0")]).contains("'grid'"));
        assert!(refused(&[("fov", "200")]).contains("'fov'"));
        assert!(refused(&[("width", "-3")]).contains("width"));
        assert!(refused(&[("connect", "any")]).contains("connect"));
        assert!(refused(&[("grid_origin", "1")]).contains("grid_origin"));
        assert!(refused(&[("grid", "1"), ("grid", "2")]).contains("more than once"));
    }

    /// Every bound `openapi.yaml` gives a numeric build option is the one the server keeps:
    /// the bound itself (or the smallest number past an exclusive one) is accepted, and the
    /// nearest number outside it refused. Schemathesis sends exactly such edge values.
    #[test]
    fn the_documented_ranges_are_the_checked_ones() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap();
        let spec: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
        let params = spec["paths"]["/scenes"]["post"]["parameters"]
            .as_sequence()
            .unwrap();
        let ok = |key: &str, value: String| {
            let query = [(key.to_owned(), value.clone())];
            if let Err(e) = options_from_query(&query) {
                panic!("{key}={value} is within openapi.yaml's range but refused: {e:?}")
            }
        };
        let refused = |key: &str, value: String| {
            let query = [(key.to_owned(), value.clone())];
            assert!(
                options_from_query(&query).is_err(),
                "{key}={value} is outside openapi.yaml's range but accepted"
            );
        };
        let mut checked = 0;
        // The build options are the query parameters (a header, `Idempotency-Key`, is a `$ref`).
        for param in params.iter().filter(|p| p["in"] == "query") {
            let key = param["name"].as_str().unwrap();
            let schema = &param["schema"];
            let bound = |name: &str| schema[name].as_f64();
            match schema["type"].as_str() {
                Some("integer") => {
                    let (lo, hi) = (bound("minimum").unwrap(), bound("maximum").unwrap());
                    ok(key, format!("{lo}"));
                    ok(key, format!("{hi}"));
                    refused(key, format!("{}", lo - 1.0));
                    refused(key, format!("{}", hi + 1.0));
                }
                Some("number") => {
                    if let Some(lo) = bound("minimum") {
                        ok(key, format!("{lo:e}"));
                        refused(key, format!("{:e}", lo.next_down()));
                    }
                    if let Some(lo) = bound("exclusiveMinimum") {
                        ok(key, format!("{:e}", lo.next_up()));
                        refused(key, format!("{lo:e}"));
                    }
                    if let Some(hi) = bound("maximum") {
                        ok(key, format!("{hi:e}"));
                        refused(key, format!("{:e}", hi.next_up()));
                    }
                    if let Some(hi) = bound("exclusiveMaximum") {
                        ok(key, format!("{:e}", hi.next_down()));
                        refused(key, format!("{hi:e}"));
                    }
                }
                _ => continue,
            }
            checked += 1;
        }
        assert!(checked >= 10, "only {checked} numeric parameters found");
    }

    #[test]
    fn the_default_name_is_the_upload_without_its_extension() {
        assert_eq!(default_name(Some("walk.zip")).as_deref(), Some("walk"));
        assert_eq!(
            default_name(Some("a/b/flat.TAR.GZ")).as_deref(),
            Some("flat")
        );
        assert_eq!(default_name(Some(".zip")), None);
        assert_eq!(default_name(None), None);
    }
}
