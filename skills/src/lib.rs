//! Skill packages (placeholder until the Skills issue lands).
