-- The planner method (issue 36): a `planner` job kind, and checkpoints of kind and method
-- `planner`. SQLite cannot alter a CHECK constraint, so `checkpoints` and `jobs` are rebuilt
-- as 0004_capture.sql rebuilt `scenes` and `jobs` (see there why the rows that reference them
-- are kept aside first and put back after the rename, all in the migration's one transaction).

-- What dropping `checkpoints` and `jobs` would delete or unset.
CREATE TABLE keep_job_metrics AS SELECT * FROM job_metrics;
CREATE TABLE keep_evaluations AS SELECT * FROM evaluations;
CREATE TABLE keep_aliases AS SELECT * FROM aliases;
CREATE TABLE keep_checkpoint_refs AS SELECT id, job_id, parent_id FROM checkpoints;
CREATE TABLE keep_job_refs AS SELECT id, input_checkpoint_id FROM jobs;

CREATE TABLE checkpoints_new (
    seq         INTEGER PRIMARY KEY AUTOINCREMENT,
    id          TEXT NOT NULL UNIQUE,
    job_id      TEXT REFERENCES jobs (id) ON DELETE SET NULL,
    scene_id    TEXT REFERENCES scenes (id) ON DELETE SET NULL,
    -- The checkpoint this one was initialised from (pretrained or fine-tuned from).
    parent_id   TEXT REFERENCES checkpoints (id) ON DELETE SET NULL,
    kind        TEXT NOT NULL CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'planner')),
    method      TEXT CHECK (method IN ('hausr', 'baseline', 'planner')),
    resolution  INTEGER NOT NULL,
    goals       TEXT NOT NULL, -- JSON array of states
    steps       INTEGER NOT NULL,
    total_steps INTEGER NOT NULL,
    finished    INTEGER NOT NULL CHECK (finished IN (0, 1)),
    metrics     TEXT NOT NULL, -- JSON object
    created_at  TEXT NOT NULL,
    preset      TEXT,
    scenes      TEXT
);
INSERT INTO checkpoints_new (seq, id, job_id, scene_id, parent_id, kind, method, resolution, goals, steps, total_steps, finished, metrics, created_at, preset, scenes)
    SELECT seq, id, job_id, scene_id, parent_id, kind, method, resolution, goals, steps, total_steps, finished, metrics, created_at, preset, scenes
    FROM checkpoints;
DROP TABLE checkpoints;
ALTER TABLE checkpoints_new RENAME TO checkpoints;
CREATE INDEX checkpoints_by_scene ON checkpoints (scene_id);
CREATE INDEX checkpoints_by_parent ON checkpoints (parent_id);

CREATE TABLE jobs_new (
    -- Submission order: workers take the lowest queued seq.
    seq                  INTEGER PRIMARY KEY AUTOINCREMENT,
    id                   TEXT NOT NULL UNIQUE,
    kind                 TEXT NOT NULL
                         CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'evaluate', 'planner', 'capture')),
    status               TEXT NOT NULL DEFAULT 'queued'
                         CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    scene_id             TEXT REFERENCES scenes (id) ON DELETE SET NULL,
    goals                TEXT NOT NULL, -- JSON array of states
    input_checkpoint_id  TEXT REFERENCES checkpoints (id) ON DELETE SET NULL,
    -- The directory checkpoints/<id>/ the job writes (and resumes from after a restart); it
    -- gets a checkpoints row when the job ends holding a checkpoint.
    output_checkpoint_id TEXT UNIQUE,
    config               TEXT NOT NULL, -- the full JobConfig as JSON, defaults resolved
    step                 INTEGER NOT NULL DEFAULT 0,
    total_steps          INTEGER NOT NULL DEFAULT 0,
    progress             REAL NOT NULL DEFAULT 0 CHECK (progress >= 0 AND progress <= 1),
    frames_per_second    REAL,
    metrics              TEXT, -- latest report's metrics, JSON object
    -- Step of the newest checkpoint durably written: where a restarted job resumes.
    checkpoint_step      INTEGER,
    error                TEXT,
    cancel_requested     INTEGER NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
    attempts             INTEGER NOT NULL DEFAULT 0,
    worker               TEXT,
    created_at           TEXT NOT NULL,
    started_at           TEXT,
    heartbeat_at         TEXT,
    finished_at          TEXT,
    expected_seconds     REAL,
    rooms                TEXT,
    -- The scene a capture job stored, and its report (JSON).
    output_scene_id      TEXT REFERENCES scenes (id) ON DELETE SET NULL,
    result               TEXT
);
INSERT INTO jobs_new (seq, id, kind, status, scene_id, goals, input_checkpoint_id, output_checkpoint_id, config, step, total_steps, progress, frames_per_second, metrics, checkpoint_step, error, cancel_requested, attempts, worker, created_at, started_at, heartbeat_at, finished_at, expected_seconds, rooms, output_scene_id, result)
    SELECT seq, id, kind, status, scene_id, goals, input_checkpoint_id, output_checkpoint_id, config, step, total_steps, progress, frames_per_second, metrics, checkpoint_step, error, cancel_requested, attempts, worker, created_at, started_at, heartbeat_at, finished_at, expected_seconds, rooms, output_scene_id, result
    FROM jobs;
DROP TABLE jobs;
ALTER TABLE jobs_new RENAME TO jobs;
CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_scene ON jobs (scene_id, status);
CREATE INDEX jobs_by_input_checkpoint ON jobs (input_checkpoint_id);

UPDATE checkpoints SET job_id = (SELECT k.job_id FROM keep_checkpoint_refs k WHERE k.id = checkpoints.id),
                       parent_id = (SELECT k.parent_id FROM keep_checkpoint_refs k WHERE k.id = checkpoints.id);
UPDATE jobs SET input_checkpoint_id = (SELECT k.input_checkpoint_id FROM keep_job_refs k WHERE k.id = jobs.id);
INSERT INTO job_metrics SELECT * FROM keep_job_metrics;
INSERT INTO evaluations SELECT * FROM keep_evaluations;
INSERT INTO aliases SELECT * FROM keep_aliases;

DROP TABLE keep_job_metrics;
DROP TABLE keep_evaluations;
DROP TABLE keep_aliases;
DROP TABLE keep_checkpoint_refs;
DROP TABLE keep_job_refs;
