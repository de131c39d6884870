-- Jobs and checkpoints over several rooms. A job row lists its rooms as JSON
-- ([{"scene": id, "goals": [...], "held_out_goals": [...]}], NULL for jobs queued before
-- rooms); `scene_id` and `goals` keep its first room. A checkpoint row lists the rooms it was
-- trained in, as its meta.json's `scenes` (JSON array of SceneRecords; NULL or [] for
-- checkpoints of one unrecorded room).
ALTER TABLE jobs ADD COLUMN rooms TEXT;
ALTER TABLE checkpoints ADD COLUMN scenes TEXT;
