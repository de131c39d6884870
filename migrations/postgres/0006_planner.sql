-- The planner method (see ../0006_planner.sql): a `planner` job kind, and checkpoints of kind
-- and method `planner`. PostgreSQL alters the CHECK constraints in place.
ALTER TABLE jobs DROP CONSTRAINT jobs_kind_check;
ALTER TABLE jobs ADD CONSTRAINT jobs_kind_check
    CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'evaluate', 'planner', 'capture'));
ALTER TABLE checkpoints DROP CONSTRAINT checkpoints_kind_check;
ALTER TABLE checkpoints ADD CONSTRAINT checkpoints_kind_check
    CHECK (kind IN ('pretrain', 'train', 'baseline', 'finetune', 'planner'));
ALTER TABLE checkpoints DROP CONSTRAINT checkpoints_method_check;
ALTER TABLE checkpoints ADD CONSTRAINT checkpoints_method_check
    CHECK (method IN ('hausr', 'baseline', 'planner'));
