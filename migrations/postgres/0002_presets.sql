-- Presets and expected times. A job row says how long it was expected to take when it was
-- queued (NULL: no job like it had been measured on that server); a checkpoint row names the
-- preset its job started from (NULL: none, or written before presets).
ALTER TABLE jobs ADD COLUMN expected_seconds DOUBLE PRECISION;
ALTER TABLE checkpoints ADD COLUMN preset TEXT;
