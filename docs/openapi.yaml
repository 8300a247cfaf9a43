openapi: 3.1.0
info:
  title: dms-server
  version: 0.1.0
  description: |
    Serves `.dms` dynamic mesh sequence files with RFC 9110 byte ranges, a JSON manifest per
    sequence, a listing, health and Prometheus metrics. See docs/http-api.md for the range
    decision table, the ETag and the consistency guarantees.

    Any request may also get, below the router: 400 (malformed request, or an HTTP/1.1 request
    without exactly one Host field), 408 (headers not received in time), 414 (request line over
    8 KiB), 431 (request head over 64 KiB); and any endpoint 405 for a method other than GET or
    HEAD. All errors are `{"error": "..."}` with `Cache-Control: no-store`.
servers:
  - url: http://127.0.0.1:8080
paths:
  /v1/sequences:
    get:
      summary: List the sequences
      parameters:
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: Every valid .dms file of the store (weak ETag, Cache-Control no-cache, gzip if accepted).
          headers:
            ETag: { $ref: '#/components/headers/WeakETag' }
          content:
            application/json:
              schema:
                type: object
                required: [sequences]
                properties:
                  sequences:
                    type: array
                    items: { $ref: '#/components/schemas/ListEntry' }
        '304': { description: If-None-Match matched. }
  /v1/sequences/{id}:
    get:
      summary: The manifest of one sequence
      parameters:
        - $ref: '#/components/parameters/Id'
        - $ref: '#/components/parameters/IfNoneMatch'
      responses:
        '200':
          description: Sizes, byte ranges of the preamble and base layer, and the whole chunk table.
          headers:
            ETag: { $ref: '#/components/headers/WeakETag' }
          content:
            application/json:
              schema: { $ref: '#/components/schemas/Manifest' }
        '304': { description: If-None-Match matched. }
        '400': { $ref: '#/components/responses/Error' }
        '404': { $ref: '#/components/responses/Error' }
        '500': { $ref: '#/components/responses/Error' }
  /v1/sequences/{id}/stream:
    parameters:
      - $ref: '#/components/parameters/Id'
      - name: v
        in: query
        required: false
        description: The version (the strong ETag without its quotes). When it matches, the response is immutable; when not, 412.
        schema: { type: string }
      - name: Range
        in: header
        required: false
        description: 'RFC 9110 byte ranges: `bytes=0-499`, `bytes=500-`, `bytes=-500`, several comma-separated. Malformed: ignored (200).'
        schema: { type: string }
      - name: If-Range
        in: header
        required: false
        description: A strong entity-tag; on mismatch (or a weak tag or a date) the whole file is sent (200).
        schema: { type: string }
      - $ref: '#/components/parameters/IfNoneMatch'
      - name: If-Match
        in: header
        required: false
        schema: { type: string }
    get:
      summary: The file, with byte ranges
      responses:
        '200':
          description: The whole file (no Range, a malformed Range, or If-Range mismatch).
          headers: &streamHeaders
            ETag: { $ref: '#/components/headers/StrongETag' }
            Accept-Ranges: { schema: { type: string, const: bytes } }
            Cache-Control:
              description: '`public, max-age=31536000, immutable` with a matching `v`, else `public, max-age=60`.'
              schema: { type: string }
            Content-Length: { schema: { type: integer } }
          content:
            application/octet-stream:
              schema: { type: string, format: binary }
        '206':
          description: One range (with Content-Range) or several (multipart/byteranges, one part per range, each with Content-Type and Content-Range).
          headers:
            <<: *streamHeaders
            Content-Range:
              description: Single range only, `bytes FIRST-LAST/LEN`.
              schema: { type: string }
          content:
            application/octet-stream:
              schema: { type: string, format: binary }
            multipart/byteranges:
              schema: { type: string, format: binary }
        '304': { description: If-None-Match matched (ETag and Cache-Control included). }
        '400': { $ref: '#/components/responses/Error' }
        '404': { $ref: '#/components/responses/Error' }
        '412': { description: 'If-Match failed, or `v` is not the current version. `Cache-Control: no-store`, even on a versioned URL.' }
        '416':
          description: 'No range satisfiable. `Cache-Control: no-store`, even on a versioned URL.'
          headers:
            Content-Range:
              description: '`bytes */LEN`'
              schema: { type: string }
    head:
      summary: The headers of the whole file (Range is ignored for HEAD)
      responses:
        '200':
          description: As GET 200, without a body.
          headers: *streamHeaders
        '304': { description: If-None-Match matched. }
  /healthz:
    get:
      summary: Liveness
      responses:
        '200':
          description: ok
          content:
            text/plain:
              schema: { type: string, const: "ok\n" }
  /metrics:
    get:
      summary: Prometheus metrics (text format 0.0.4)
      responses:
        '200':
          description: Requests by route and status, body bytes, latency histogram, range requests by outcome, cache.
          content:
            text/plain:
              schema: { type: string }
components:
  parameters:
    Id:
      name: id
      in: path
      required: true
      description: The file stem; 1 to 128 of A-Z a-z 0-9 . _ -, not starting with a dot.
      schema: { type: string, pattern: '^[A-Za-z0-9_-][A-Za-z0-9._-]{0,127}$' }
    IfNoneMatch:
      name: If-None-Match
      in: header
      required: false
      schema: { type: string }
  headers:
    StrongETag:
      description: '`"dms1-<preamble crc><base crc>-<length hex>-<base layer FNV-1a 64>"`, derived from content.'
      schema: { type: string }
    WeakETag:
      schema: { type: string }
  responses:
    Error:
      description: An error.
      content:
        application/json:
          schema:
            type: object
            required: [error]
            properties:
              error: { type: string }
  schemas:
    Span:
      type: object
      required: [offset, length]
      properties:
        offset: { type: integer, minimum: 0 }
        length: { type: integer, minimum: 0 }
    ListEntry:
      type: object
      required: [id, vertices, frames, bytes, base_len, etag, manifest, stream]
      properties:
        id: { type: string }
        vertices: { type: integer }
        frames: { type: integer }
        bytes: { type: integer }
        base_len: { type: integer, description: The preamble and base layer are bytes 0..base_len (one range request). }
        fps: { type: [number, 'null'], minimum: 0.001, maximum: 1000, description: The file's recorded frame rate (format 2.3), or the optional sidecar ID.json's, which overrides it (a sidecar value outside 0.001 to 1000 is ignored). }
        duration_s: { type: [number, 'null'] }
        etag: { type: string }
        manifest: { type: string }
        stream: { type: string }
    Chunk:
      type: object
      required: [offset, length, crc32, cluster, band, stream, plane]
      properties:
        offset: { type: integer }
        length: { type: integer }
        crc32: { type: integer, description: CRC-32 (IEEE) of the chunk bytes. }
        cluster: { type: integer }
        band: { type: integer, description: Band group (0 when all bands share one stream). }
        stream: { type: integer, description: "The cluster's CSPECK stream: the band group, or with split streams (format 2.6) band group stream / split." }
        plane: { type: integer, description: Bit-plane level, 0 = most significant. }
        kg_after: { type: [number, 'null'], description: KG error (%) after this chunk and all before it in file order. }
    Manifest:
      type: object
      required: [id, format, vertices, frames, triangles, clusters, planes, size, etag, stream, preamble, base_layer, base, chunks]
      properties:
        id: { type: string }
        format: { type: string, examples: ['1.0'] }
        vertices: { type: integer }
        frames: { type: integer }
        triangles: { type: integer }
        clusters: { type: integer }
        planes: { type: integer, description: Q, bit-plane levels of the stream. }
        coder: { type: string, enum: [speck, range, unknown] }
        transform: { type: string, enum: [none, sgwt] }
        fps: { type: [number, 'null'] }
        duration_s: { type: [number, 'null'] }
        size: { type: integer }
        etag: { type: string }
        stream: { type: string, description: Versioned stream URL (immutable). }
        preamble: { $ref: '#/components/schemas/Span' }
        base_layer: { $ref: '#/components/schemas/Span' }
        base: { $ref: '#/components/schemas/Span', description: Preamble plus base layer, what a decoder needs first. }
        cluster_table:
          type: array
          items:
            type: object
            properties:
              start_frame: { type: integer }
              frames: { type: integer }
              planes: { type: integer }
              bands: { type: integer, description: Band groups. }
              split: { type: integer, description: CSPECK streams per band group (format 2.6; 1 before). }
        chunks:
          type: array
          items: { $ref: '#/components/schemas/Chunk' }
