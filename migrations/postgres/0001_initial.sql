-- hausr's state on PostgreSQL: the same tables, columns and constraints as the SQLite schema
-- (../0001_initial.sql), in the types sqlx's Any driver shares between the two: BIGINT for
-- integers and 0/1 flags, DOUBLE PRECISION for reals, TEXT for ids, JSON and RFC 3339 UTC
-- timestamps (fixed-width, so they compare in time order as text). `seq` is an identity
-- column: listings and the queue are in insertion order.

CREATE TABLE scenes (
    seq               BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id                TEXT NOT NULL UNIQUE,
    name              TEXT NOT NULL,
    states            BIGINT NOT NULL CHECK (states > 0),
    view_width        BIGINT NOT NULL CHECK (view_width > 0),
    view_height       BIGINT NOT NULL CHECK (view_height > 0),
    unreachable_pairs BIGINT NOT NULL CHECK (unreachable_pairs >= 0),
    blocked_moves     BIGINT NOT NULL CHECK (blocked_moves >= 0),
    -- What the upload was; every scene is stored as a native zip whatever it came as.
    source_format     TEXT NOT NULL CHECK (source_format IN ('zip', 'tar.gz', 'hdf5', 'generated')),
    file_bytes        BIGINT NOT NULL CHECK (file_bytes >= 0),
    created_at        TEXT NOT NULL
);

CREATE TABLE goals (
    seq            BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id             TEXT NOT NULL UNIQUE,
    scene_id       TEXT NOT NULL REFERENCES scenes (id) ON DELETE CASCADE,
    state          BIGINT NOT NULL CHECK (state >= 0),
    source         TEXT NOT NULL CHECK (source IN ('state', 'image')),
    -- Mean absolute difference (0..255) between the preprocessed image and the matched view.
    match_distance DOUBLE PRECISION,
    has_image      BIGINT NOT NULL CHECK (has_image IN (0, 1)),
    created_at     TEXT NOT NULL,
    -- A state is a goal once; registering it again returns the first registration.
    UNIQUE (scene_id, state)
);

CREATE TABLE checkpoints (
    seq         BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id          TEXT NOT NULL UNIQUE,
    job_id      TEXT, -- REFERENCES jobs (id): added below, once jobs exists
    scene_id    TEXT REFERENCES scenes (id) ON DELETE SET NULL,
    -- The checkpoint this one was initialised from (pretrained or fine-tuned from).
    parent_id   TEXT REFERENCES checkpoints (id) ON DELETE SET NULL,
    kind        TEXT NOT NULL CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune')),
    method      TEXT CHECK (method IN ('hausr', 'baseline')),
    resolution  BIGINT NOT NULL,
    goals       TEXT NOT NULL, -- JSON array of states
    steps       BIGINT NOT NULL,
    total_steps BIGINT NOT NULL,
    finished    BIGINT NOT NULL CHECK (finished IN (0, 1)),
    metrics     TEXT NOT NULL, -- JSON object
    created_at  TEXT NOT NULL
);
CREATE INDEX checkpoints_by_scene ON checkpoints (scene_id);
CREATE INDEX checkpoints_by_parent ON checkpoints (parent_id);

CREATE TABLE jobs (
    -- Submission order: workers take the lowest queued seq.
    seq                  BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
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
    step                 BIGINT NOT NULL DEFAULT 0,
    total_steps          BIGINT NOT NULL DEFAULT 0,
    progress             DOUBLE PRECISION NOT NULL DEFAULT 0 CHECK (progress >= 0 AND progress <= 1),
    frames_per_second    DOUBLE PRECISION,
    metrics              TEXT, -- latest report's metrics, JSON object
    -- Step of the newest checkpoint durably written: where a restarted job resumes.
    checkpoint_step      BIGINT,
    error                TEXT,
    cancel_requested     BIGINT NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
    attempts             BIGINT NOT NULL DEFAULT 0,
    worker               TEXT,
    created_at           TEXT NOT NULL,
    started_at           TEXT,
    heartbeat_at         TEXT,
    finished_at          TEXT
);
CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_scene ON jobs (scene_id, status);
CREATE INDEX jobs_by_input_checkpoint ON jobs (input_checkpoint_id);
ALTER TABLE checkpoints ADD FOREIGN KEY (job_id) REFERENCES jobs (id) ON DELETE SET NULL;

-- One row per progress report: the series behind GET /jobs/{id}/metrics.
CREATE TABLE job_metrics (
    seq               BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    job_id            TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    step              BIGINT NOT NULL,
    total_steps       BIGINT NOT NULL,
    frames_per_second DOUBLE PRECISION NOT NULL,
    metrics           TEXT NOT NULL, -- JSON object
    recorded_at       TEXT NOT NULL
);
CREATE INDEX job_metrics_by_job ON job_metrics (job_id, step);

CREATE TABLE evaluations (
    seq           BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id            TEXT NOT NULL UNIQUE,
    checkpoint_id TEXT NOT NULL REFERENCES checkpoints (id) ON DELETE CASCADE,
    job_id        TEXT REFERENCES jobs (id) ON DELETE SET NULL,
    report        TEXT NOT NULL, -- the EvaluationReport as JSON
    created_at    TEXT NOT NULL
);
CREATE INDEX evaluations_by_checkpoint ON evaluations (checkpoint_id, seq);
