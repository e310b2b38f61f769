//! The memory file's tables, and the upgrades from each older schema version.

/// Version 1 -> 2: the understood intent of the words; NULL for the rows already there.
pub(crate) const UPGRADE_1_TO_2: &str = "ALTER TABLE records ADD COLUMN said_intent INTEGER;";
/// Version 2 -> 3: reflection by counterfactual replay; NULL for the rows already there.
pub(crate) const UPGRADE_2_TO_3: &str = "ALTER TABLE records ADD COLUMN reflection TEXT;";

pub(crate) const SCHEMA: &str = "
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE experiences (
    id INTEGER PRIMARY KEY,
    text TEXT NOT NULL UNIQUE,
    embedding BLOB NOT NULL,
    crc INTEGER NOT NULL
);
CREATE TABLE records (
    id INTEGER PRIMARY KEY,
    scenario INTEGER NOT NULL,
    block_style INTEGER NOT NULL,
    features BLOB NOT NULL,
    experience_id INTEGER NOT NULL REFERENCES experiences(id),
    intent INTEGER NOT NULL,
    style INTEGER NOT NULL,
    instruction TEXT NOT NULL,
    ehmi TEXT NOT NULL,
    action INTEGER NOT NULL,
    episode_seed INTEGER NOT NULL,
    step INTEGER NOT NULL,
    model_tag TEXT NOT NULL,
    crc INTEGER NOT NULL,
    said_intent INTEGER,
    reflection TEXT
);
CREATE INDEX records_by_block ON records (scenario, block_style);
";
