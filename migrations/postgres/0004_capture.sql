-- Scenes built from walk-through captures (see ../0004_capture.sql): a `capture` job kind, the
-- scene it stored and its report, and 'capture' as a scene's source format. PostgreSQL alters
-- the CHECK constraints in place (named <table>_<column>_check, as it named them).
ALTER TABLE jobs DROP CONSTRAINT jobs_kind_check;
ALTER TABLE jobs ADD CONSTRAINT jobs_kind_check
    CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'evaluate', 'capture'));
ALTER TABLE scenes DROP CONSTRAINT scenes_source_format_check;
ALTER TABLE scenes ADD CONSTRAINT scenes_source_format_check
    CHECK (source_format IN ('zip', 'tar.gz', 'hdf5', 'generated', 'capture'));
ALTER TABLE jobs ADD COLUMN output_scene_id TEXT REFERENCES scenes (id) ON DELETE SET NULL;
ALTER TABLE jobs ADD COLUMN result TEXT;
