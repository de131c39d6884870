-- Scenes built from walk-through captures. A `capture` job builds a scene from an uploaded
-- capture: `output_scene_id` names the scene it stored, `result` holds its report (JSON, the
-- capture::CaptureReport). Scenes it stores have source_format 'capture'.
--
-- SQLite cannot alter a CHECK constraint, so `scenes` and `jobs` are rebuilt: create the new
-- table, copy the rows, drop the old one, rename the new one, recreate the indexes
-- (https://www.sqlite.org/lang_altertable.html#otheralter). SQLite's recipe turns foreign keys
-- off first, but that pragma is a no-op inside a transaction, and sqlx (0.8) runs every SQLite
-- migration in one, whatever its first line says. With foreign keys on, dropping the old
-- table runs the ON DELETE actions of the rows that reference it (goals and job metrics are
-- deleted, checkpoints', jobs' and evaluations' references set to NULL), so those are kept
-- aside first and put back after the rename: rows reference tables by name, and the new
-- table has the old one's name and ids. It all happens in the migration's one transaction.

-- What dropping `scenes` would delete or unset.
CREATE TABLE keep_goals AS SELECT * FROM goals;
CREATE TABLE keep_scene_refs AS
    SELECT 'checkpoint' AS owner, id, scene_id FROM checkpoints WHERE scene_id IS NOT NULL
    UNION ALL SELECT 'job', id, scene_id FROM jobs WHERE scene_id IS NOT NULL;

CREATE TABLE scenes_new (
    seq               INTEGER PRIMARY KEY AUTOINCREMENT,
    id                TEXT NOT NULL UNIQUE,
    name              TEXT NOT NULL,
    states            INTEGER NOT NULL CHECK (states > 0),
    view_width        INTEGER NOT NULL CHECK (view_width > 0),
    view_height       INTEGER NOT NULL CHECK (view_height > 0),
    unreachable_pairs INTEGER NOT NULL CHECK (unreachable_pairs >= 0),
    blocked_moves     INTEGER NOT NULL CHECK (blocked_moves >= 0),
    -- What the upload was; every scene is stored as a native zip whatever it came as.
    source_format     TEXT NOT NULL
                      CHECK (source_format IN ('zip', 'tar.gz', 'hdf5', 'generated', 'capture')),
    file_bytes        INTEGER NOT NULL CHECK (file_bytes >= 0),
    created_at        TEXT NOT NULL
);
INSERT INTO scenes_new (seq, id, name, states, view_width, view_height, unreachable_pairs,
                        blocked_moves, source_format, file_bytes, created_at)
    SELECT seq, id, name, states, view_width, view_height, unreachable_pairs,
           blocked_moves, source_format, file_bytes, created_at
    FROM scenes;
DROP TABLE scenes;
ALTER TABLE scenes_new RENAME TO scenes;

INSERT INTO goals SELECT * FROM keep_goals;
UPDATE checkpoints SET scene_id = (SELECT k.scene_id FROM keep_scene_refs k
                                   WHERE k.owner = 'checkpoint' AND k.id = checkpoints.id)
    WHERE id IN (SELECT id FROM keep_scene_refs WHERE owner = 'checkpoint');
UPDATE jobs SET scene_id = (SELECT k.scene_id FROM keep_scene_refs k
                            WHERE k.owner = 'job' AND k.id = jobs.id)
    WHERE id IN (SELECT id FROM keep_scene_refs WHERE owner = 'job');

-- What dropping `jobs` would delete or unset.
CREATE TABLE keep_job_metrics AS SELECT * FROM job_metrics;
CREATE TABLE keep_job_refs AS
    SELECT 'checkpoint' AS owner, id, job_id FROM checkpoints WHERE job_id IS NOT NULL
    UNION ALL SELECT 'evaluation', id, job_id FROM evaluations WHERE job_id IS NOT NULL;

CREATE TABLE jobs_new (
    -- Submission order: workers take the lowest queued seq.
    seq                  INTEGER PRIMARY KEY AUTOINCREMENT,
    id                   TEXT NOT NULL UNIQUE,
    kind                 TEXT NOT NULL
                         CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'evaluate', 'capture')),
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
INSERT INTO jobs_new (seq, id, kind, status, scene_id, goals, input_checkpoint_id,
                      output_checkpoint_id, config, step, total_steps, progress,
                      frames_per_second, metrics, checkpoint_step, error, cancel_requested,
                      attempts, worker, created_at, started_at, heartbeat_at, finished_at,
                      expected_seconds, rooms)
    SELECT seq, id, kind, status, scene_id, goals, input_checkpoint_id,
           output_checkpoint_id, config, step, total_steps, progress,
           frames_per_second, metrics, checkpoint_step, error, cancel_requested,
           attempts, worker, created_at, started_at, heartbeat_at, finished_at,
           expected_seconds, rooms
    FROM jobs;
DROP TABLE jobs;
ALTER TABLE jobs_new RENAME TO jobs;
CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_scene ON jobs (scene_id, status);
CREATE INDEX jobs_by_input_checkpoint ON jobs (input_checkpoint_id);

INSERT INTO job_metrics SELECT * FROM keep_job_metrics;
UPDATE checkpoints SET job_id = (SELECT k.job_id FROM keep_job_refs k
                                 WHERE k.owner = 'checkpoint' AND k.id = checkpoints.id)
    WHERE id IN (SELECT id FROM keep_job_refs WHERE owner = 'checkpoint');
UPDATE evaluations SET job_id = (SELECT k.job_id FROM keep_job_refs k
                                 WHERE k.owner = 'evaluation' AND k.id = evaluations.id)
    WHERE id IN (SELECT id FROM keep_job_refs WHERE owner = 'evaluation');

DROP TABLE keep_goals;
DROP TABLE keep_scene_refs;
DROP TABLE keep_job_metrics;
DROP TABLE keep_job_refs;
