-- Checkpoint aliases: a name a robot pins (`PUT /aliases/{name}`), pointing at one checkpoint
-- and movable to another in one statement. Usable wherever a checkpoint id is (`/act`, jobs).
-- Deleting the checkpoint deletes its aliases.
CREATE TABLE aliases (
    name          TEXT PRIMARY KEY,
    checkpoint_id TEXT NOT NULL REFERENCES checkpoints (id) ON DELETE CASCADE,
    created_at    TEXT NOT NULL,
    updated_at    TEXT NOT NULL
);
CREATE INDEX aliases_by_checkpoint ON aliases (checkpoint_id);
