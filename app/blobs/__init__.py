"""Blob storage: the BlobStore interface and the local-folder implementation."""

from app.blobs.base import BlobKeyError, BlobNotFound, BlobStore, new_blob_key, validate_blob_key
from app.blobs.local import LocalBlobStore

__all__ = ["BlobKeyError", "BlobNotFound", "BlobStore", "LocalBlobStore", "new_blob_key", "validate_blob_key"]
