"""Tests of vscli.tracking."""
