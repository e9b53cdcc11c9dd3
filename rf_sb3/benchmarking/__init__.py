"""Benchmark harness: methods (plug-in registry), cached runs, markdown and CSV tables."""

from __future__ import annotations

from rf_sb3.benchmarking.cache import ResultCache, dataset_fingerprint
from rf_sb3.benchmarking.datasets import EVAL_SETS, EvalSet, eval_set
from rf_sb3.benchmarking.methods import (
    METHODS,
    Method,
    MethodResult,
    SolverMethod,
    make_method,
    parse_spec,
    register_method,
)
from rf_sb3.benchmarking.runner import BenchmarkResult, run_benchmark
from rf_sb3.benchmarking.tables import csv_table, markdown_table, summarize, write_rows_csv, write_tables

__all__ = [
    "EVAL_SETS",
    "METHODS",
    "BenchmarkResult",
    "EvalSet",
    "Method",
    "MethodResult",
    "ResultCache",
    "SolverMethod",
    "csv_table",
    "dataset_fingerprint",
    "eval_set",
    "make_method",
    "markdown_table",
    "parse_spec",
    "register_method",
    "run_benchmark",
    "summarize",
    "write_rows_csv",
    "write_tables",
]
