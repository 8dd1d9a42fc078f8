"""Running a method on a benchmark: episodes, tasks, executors, the resumable runner and its results store."""
