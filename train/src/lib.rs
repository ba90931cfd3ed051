//! Training (filled by the training issue).
