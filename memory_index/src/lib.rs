//! The Actor's memory: records, style partitions, two-layer retrieval, HNSW, persistence.
//!
//! Nothing is implemented here yet (issue 4). The crate exists so that the workspace has the
//! layout of the design; it exports no API, so nothing can mistake it for a working memory.
