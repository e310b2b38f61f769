//! The Reasoner's models: a GGUF Llama-family LLM and the MiniLM sentence embedder, on candle.
//!
//! Nothing is implemented here yet (issue 3). The crate exists so that the workspace has the
//! layout of the design; it exports no API, so nothing can mistake it for a working Reasoner.
