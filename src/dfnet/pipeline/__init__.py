"""Whole-pipeline orchestration (the top layer): resumable stages and the end-to-end demo."""
