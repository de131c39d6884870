-- Requests a client may send again after a network error (`POST /scenes`, `POST /jobs` with an
-- `Idempotency-Key` header): the key, what the request was (its route and a SHA-256 of its
-- query, content type and body) and, once answered with success, the answer, so that a retry
-- gets the first scene or job instead of a second one. `status` is NULL while the first
-- request is being handled. Rows older than a day are deleted when a key is claimed.
CREATE TABLE idempotency_keys (
    request_key  TEXT PRIMARY KEY,
    route        TEXT NOT NULL,
    digest       TEXT NOT NULL,
    status       INTEGER,
    location     TEXT,
    content_type TEXT,
    body         TEXT,
    created_at   TEXT NOT NULL
);
CREATE INDEX idempotency_keys_by_age ON idempotency_keys (created_at);
