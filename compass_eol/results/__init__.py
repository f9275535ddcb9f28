"""The run record, the SQLite and PostgreSQL stores (spool and sync), reports and their plots
(docs/results.md).
"""
