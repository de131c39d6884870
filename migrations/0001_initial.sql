-- hausr's state: scenes, their goals, jobs with their metric series, checkpoints and
-- evaluations. Files (scene archives, goal images, checkpoint directories) live under the data
-- dir, named by these rows' ids; rows are the truth, a file without a row is garbage.
--
-- Each table keeps its insertion order in `seq` (listings are in that order: timestamps tie
-- within a millisecond, and VACUUM may renumber the rowid of a table whose key is text).
-- Timestamps are RFC 3339 UTC text. String literals are single-quoted (SQLite would take a
-- double-quoted one for an identifier when no column matches, hiding typos).

CREATE TABLE scenes (
    seq               INTEGER PRIMARY KEY AUTOINCREMENT,
    id                TEXT NOT NULL UNIQUE,
    name              TEXT NOT NULL,
    states            INTEGER NOT NULL CHECK (states > 0),
    view_width        INTEGER NOT NULL CHECK (view_width > 0),
    view_height       INTEGER NOT NULL CHECK (view_height > 0),
    unreachable_pairs INTEGER NOT NULL CHECK (unreachable_pairs >= 0),
    blocked_moves     INTEGER NOT NULL CHECK (blocked_moves >= 0),
    -- What the upload was; every scene is stored as a native zip whatever it came as.
    source_format     TEXT NOT NULL CHECK (source_format IN ('zip', 'tar.gz', 'hdf5', 'generated')),
    file_bytes        INTEGER NOT NULL CHECK (file_bytes >= 0),
    created_at        TEXT NOT NULL
);

CREATE TABLE goals (
    seq            INTEGER PRIMARY KEY AUTOINCREMENT,
    id             TEXT NOT NULL UNIQUE,
    scene_id       TEXT NOT NULL REFERENCES scenes (id) ON DELETE CASCADE,
    state          INTEGER NOT NULL CHECK (state >= 0),
    source         TEXT NOT NULL CHECK (source IN ('state', 'image')),
    -- Mean absolute difference (0..255) between the preprocessed image and the matched view.
    match_distance REAL,
    has_image      INTEGER NOT NULL CHECK (has_image IN (0, 1)),
    created_at     TEXT NOT NULL,
    -- A state is a goal once; registering it again returns the first registration.
    UNIQUE (scene_id, state)
);

CREATE TABLE checkpoints (
    seq         INTEGER PRIMARY KEY AUTOINCREMENT,
    id          TEXT NOT NULL UNIQUE,
    job_id      TEXT REFERENCES jobs (id) ON DELETE SET NULL,
    scene_id    TEXT REFERENCES scenes (id) ON DELETE SET NULL,
    -- The checkpoint this one was initialised from (pretrained or fine-tuned from).
    parent_id   TEXT REFERENCES checkpoints (id) ON DELETE SET NULL,
    kind        TEXT NOT NULL CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune')),
    method      TEXT CHECK (method IN ('hausr', 'baseline')),
    resolution  INTEGER NOT NULL,
    goals       TEXT NOT NULL, -- JSON array of states
    steps       INTEGER NOT NULL,
    total_steps INTEGER NOT NULL,
    finished    INTEGER NOT NULL CHECK (finished IN (0, 1)),
    metrics     TEXT NOT NULL, -- JSON object
    created_at  TEXT NOT NULL
);
CREATE INDEX checkpoints_by_scene ON checkpoints (scene_id);
CREATE INDEX checkpoints_by_parent ON checkpoints (parent_id);

CREATE TABLE jobs (
    -- Submission order: workers take the lowest queued seq.
    seq                  INTEGER PRIMARY KEY AUTOINCREMENT,
    id                   TEXT NOT NULL UNIQUE,
    kind                 TEXT NOT NULL
                         CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'evaluate')),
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
    finished_at          TEXT
);
CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_scene ON jobs (scene_id, status);
CREATE INDEX jobs_by_input_checkpoint ON jobs (input_checkpoint_id);

-- One row per progress report: the series behind GET /jobs/{id}/metrics.
CREATE TABLE job_metrics (
    seq               INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id            TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    step              INTEGER NOT NULL,
    total_steps       INTEGER NOT NULL,
    frames_per_second REAL NOT NULL,
    metrics           TEXT NOT NULL, -- JSON object
    recorded_at       TEXT NOT NULL
);
CREATE INDEX job_metrics_by_job ON job_metrics (job_id, step);

CREATE TABLE evaluations (
    seq           INTEGER PRIMARY KEY AUTOINCREMENT,
    id            TEXT NOT NULL UNIQUE,
    checkpoint_id TEXT NOT NULL REFERENCES checkpoints (id) ON DELETE CASCADE,
    job_id        TEXT REFERENCES jobs (id) ON DELETE SET NULL,
    report        TEXT NOT NULL, -- the EvaluationReport as JSON
    created_at    TEXT NOT NULL
);
CREATE INDEX evaluations_by_checkpoint ON evaluations (checkpoint_id, seq);
