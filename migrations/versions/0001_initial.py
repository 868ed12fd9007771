"""initial schema: objects, jobs, api_keys

Revision ID: 0001
Revises:
Create Date: 2025-01-01
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "objects",
        sa.Column("id", sa.String(40), primary_key=True),
        sa.Column("name", sa.String(200), nullable=True),
        sa.Column("external_id", sa.String(200), nullable=True),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("idempotency_key", sa.String(64), nullable=False),
        sa.Column("file_name", sa.String(255), nullable=True),
        sa.Column("file_type", sa.String(16), nullable=True),
        sa.Column("file_sha256", sa.String(64), nullable=False),
        sa.Column("file_size", sa.Integer(), nullable=False),
        sa.Column("options", sa.JSON(), nullable=False),
        sa.Column("units_requested", sa.String(8), nullable=False),
        sa.Column("units", sa.String(8), nullable=True),
        sa.Column("units_inferred", sa.Boolean(), nullable=False),
        sa.Column("units_reason", sa.Text(), nullable=True),
        sa.Column("num_faces", sa.Integer(), nullable=True),
        sa.Column("content_hash", sa.String(64), nullable=True),
        sa.Column("diameter_mm", sa.Float(), nullable=True),
        sa.Column("models_info", sa.JSON(), nullable=True),
        sa.Column("source_blob", sa.String(100), nullable=False),
        sa.Column("templates_blob", sa.String(100), nullable=True),
        sa.Column("num_templates", sa.Integer(), nullable=True),
        sa.Column("visual_backend", sa.String(64), nullable=True),
        sa.Column("visual_version", sa.String(64), nullable=True),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.Column("ready_at", sa.DateTime(), nullable=True),
        sa.UniqueConstraint("idempotency_key", name="uq_objects_idempotency_key"),
    )
    op.create_index("ix_objects_name", "objects", ["name"])
    op.create_index("ix_objects_external_id", "objects", ["external_id"])
    op.create_index("ix_objects_status", "objects", ["status"])
    op.create_index("ix_objects_file_sha256", "objects", ["file_sha256"])

    op.create_table(
        "jobs",
        sa.Column("id", sa.String(40), primary_key=True),
        sa.Column("object_id", sa.String(40), sa.ForeignKey("objects.id", ondelete="CASCADE"), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("progress_done", sa.Integer(), nullable=False),
        sa.Column("progress_total", sa.Integer(), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("max_attempts", sa.Integer(), nullable=False),
        sa.Column("cancel_requested", sa.Boolean(), nullable=False),
        sa.Column("error_code", sa.String(64), nullable=True),
        sa.Column("error_message", sa.Text(), nullable=True),
        sa.Column("timings", sa.JSON(), nullable=False),
        sa.Column("worker", sa.String(100), nullable=True),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("updated_at", sa.DateTime(), nullable=False),
        sa.Column("started_at", sa.DateTime(), nullable=True),
        sa.Column("finished_at", sa.DateTime(), nullable=True),
        sa.Column("heartbeat_at", sa.DateTime(), nullable=True),
    )
    op.create_index("ix_jobs_object_id", "jobs", ["object_id"])
    op.create_index("ix_jobs_status", "jobs", ["status"])

    op.create_table(
        "api_keys",
        sa.Column("id", sa.String(32), primary_key=True),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("roles", sa.String(200), nullable=False),
        sa.Column("salt", sa.String(64), nullable=False),
        sa.Column("secret_hash", sa.String(64), nullable=False),
        sa.Column("created_at", sa.DateTime(), nullable=False),
        sa.Column("revoked_at", sa.DateTime(), nullable=True),
        sa.Column("last_used_at", sa.DateTime(), nullable=True),
    )


def downgrade() -> None:
    op.drop_table("api_keys")
    op.drop_index("ix_jobs_status", "jobs")
    op.drop_index("ix_jobs_object_id", "jobs")
    op.drop_table("jobs")
    for ix in ("ix_objects_file_sha256", "ix_objects_status", "ix_objects_external_id", "ix_objects_name"):
        op.drop_index(ix, "objects")
    op.drop_table("objects")
