openapi: 3.0.3
info:
  title: Sieve policy server
  version: 0.1.0
  description: |
    REST interface of `sieve serve`: a pruning-aware, preference-conditioned
    vision-language-action policy. An act request sends camera images and a command such as
    "open the drawer carefully"; the answer holds the action chunk, the task instruction and
    preference as parsed, the visual tokens the policy kept, and per-stage timing.
    Every error is `{"error": {"code", "type", "message"}}` with `code` equal to the HTTP status.
    This file is the single source of truth: the contract tests validate live responses against it.
  license:
    name: MIT
    url: https://opensource.org/licenses/MIT
servers:
  - url: http://127.0.0.1:8080
    description: the default listen address
tags:
  - name: probes
    description: liveness and readiness
  - name: model
    description: what the loaded policy expects and returns
  - name: act
    description: inference
  - name: ops
    description: metrics, dashboard, this document
security:
  - {}
  - bearerAuth: []
  - apiKeyHeader: []
paths:
  /v1/health:
    get:
      tags: [probes]
      operationId: getHealth
      summary: Liveness; always fast, never waits for the model
      security: []
      responses:
        "200":
          description: The process is up.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Health"
        "405":
          $ref: "#/components/responses/MethodNotAllowed"
  /v1/ready:
    get:
      tags: [probes]
      operationId: getReady
      summary: Readiness; 503 until the model is loaded and a warm-up inference ran
      security: []
      responses:
        "200":
          description: Ready for act requests.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Ready"
        "405":
          $ref: "#/components/responses/MethodNotAllowed"
        "503":
          $ref: "#/components/responses/Unavailable"
  /v1/model:
    get:
      tags: [model]
      operationId: getModel
      summary: Model metadata
      responses:
        "200":
          description: Cameras, state, action, token budget, objectives, preference words, evaluation.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/ModelInfo"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "503":
          $ref: "#/components/responses/Unavailable"
  /v1/act:
    post:
      tags: [act]
      operationId: postAct
      summary: One observation in, an action chunk out
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/ActRequest"
          multipart/form-data:
            schema:
              $ref: "#/components/schemas/ActForm"
      responses:
        "200":
          description: The action chunk with the parsed command, pruning and timing.
          headers:
            X-Request-Id:
              description: The request id, when one was given.
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/ActResponse"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "413":
          $ref: "#/components/responses/TooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/Unprocessable"
        "429":
          $ref: "#/components/responses/QueueFull"
        "503":
          $ref: "#/components/responses/Unavailable"
        "504":
          $ref: "#/components/responses/Timeout"
  /v1/act/overlay:
    post:
      tags: [act]
      operationId: postActOverlay
      summary: The same input; a PNG of the camera views with the kept patches outlined
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/ActRequest"
          multipart/form-data:
            schema:
              $ref: "#/components/schemas/ActForm"
      responses:
        "200":
          description: Views side by side, upscaled 4x; dropped patches dimmed.
          headers:
            X-Sieve-Kept:
              description: kept tokens / total tokens, e.g. 64/128
              schema:
                type: string
          content:
            image/png:
              schema:
                type: string
                format: binary
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "413":
          $ref: "#/components/responses/TooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/Unprocessable"
        "429":
          $ref: "#/components/responses/QueueFull"
        "503":
          $ref: "#/components/responses/Unavailable"
        "504":
          $ref: "#/components/responses/Timeout"
  /act:
    post:
      tags: [act]
      operationId: postOpenVlaAct
      summary: OpenVLA-compatible act (json-numpy wire format)
      description: |
        The body of OpenVLA's `vla-scripts/deploy.py`: `image` (json-numpy uint8 array of
        shape (H, W, 3), or nested lists), `instruction`, optional `unnorm_key` (accepted and
        ignored: normalisation lives in the checkpoint). OpenVLA-OFT keys `full_image`,
        `*wrist*` and `state` are accepted too. Images of any size are resized to the model's.
        A body `{"encoded": "<the same JSON as a string>"}` is answered with a JSON string
        holding the answer (OpenVLA's double encoding). The answer is the first action of the
        chunk as a json-numpy float32 array, or with `return_chunk: true` a list of arrays.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              oneOf:
                - $ref: "#/components/schemas/OpenVlaRequest"
                - $ref: "#/components/schemas/OpenVlaEncoded"
      responses:
        "200":
          description: A json-numpy action, a list of them, or a JSON string of either.
          content:
            application/json:
              schema:
                oneOf:
                  - $ref: "#/components/schemas/NumpyArray"
                  - type: array
                    items:
                      $ref: "#/components/schemas/NumpyArray"
                  - type: string
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "413":
          $ref: "#/components/responses/TooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/Unprocessable"
        "429":
          $ref: "#/components/responses/QueueFull"
        "503":
          $ref: "#/components/responses/Unavailable"
        "504":
          $ref: "#/components/responses/Timeout"
  /metrics:
    get:
      tags: [ops]
      operationId: getMetrics
      summary: Prometheus metrics (text exposition format 0.0.4)
      responses:
        "200":
          description: Requests by route and status, latency histograms per stage, queue depth, batch sizes, kept tokens.
          content:
            text/plain:
              schema:
                type: string
        "401":
          $ref: "#/components/responses/Unauthorized"
  /:
    get:
      tags: [ops]
      operationId: getDashboard
      summary: The dashboard page
      security: []
      responses:
        "200":
          description: HTML
          content:
            text/html:
              schema:
                type: string
        "404":
          $ref: "#/components/responses/NotFound"
  /v1/openapi.yaml:
    get:
      tags: [ops]
      operationId: getOpenApi
      summary: This document
      security: []
      responses:
        "200":
          description: YAML
          content:
            application/yaml:
              schema:
                type: string
        "404":
          $ref: "#/components/responses/NotFound"
components:
  securitySchemes:
    bearerAuth:
      type: http
      scheme: bearer
      description: Required on every route but health, readiness, the dashboard and this document when the server runs with --api-key-file.
    apiKeyHeader:
      type: apiKey
      in: header
      name: X-Api-Key
  responses:
    BadRequest:
      description: Malformed JSON, wrong types, out-of-range values, unknown fields.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    Unauthorized:
      description: Missing or invalid API key.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    NotFound:
      description: No such route.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    MethodNotAllowed:
      description: The route exists with other methods (see the Allow header).
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    TooLarge:
      description: The body is over the limit (--max-body-mb).
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    UnsupportedMediaType:
      description: Content-Type is not application/json or multipart/form-data.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    Unprocessable:
      description: Well-formed but unusable input - an image that does not decode or has the wrong size, an unknown camera, a state of the wrong length.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    QueueFull:
      description: The inference queue is full; retry after Retry-After seconds.
      headers:
        Retry-After:
          schema:
            type: integer
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    Unavailable:
      description: The model is loading or the server is shutting down.
      headers:
        Retry-After:
          schema:
            type: integer
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    Timeout:
      description: The model did not answer within --request-timeout.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
  schemas:
    Error:
      type: object
      additionalProperties: false
      required: [error]
      properties:
        error:
          type: object
          additionalProperties: false
          required: [code, type, message]
          properties:
            code:
              type: integer
              minimum: 400
              maximum: 599
            type:
              type: string
              enum:
                - invalid_request_error
                - authentication_error
                - permission_error
                - not_found_error
                - method_not_allowed_error
                - payload_too_large_error
                - unsupported_media_type_error
                - unprocessable_input_error
                - queue_full_error
                - unavailable_error
                - timeout_error
                - server_error
            message:
              type: string
    Health:
      type: object
      required: [status]
      properties:
        status:
          type: string
          enum: [ok]
    Ready:
      type: object
      required: [status]
      properties:
        status:
          type: string
          enum: [ready]
    Image:
      description: A base64 PNG or JPEG (a data URL prefix is allowed), or raw RGB pixels.
      oneOf:
        - type: string
          format: byte
        - $ref: "#/components/schemas/RawImage"
        - $ref: "#/components/schemas/NumpyArray"
    RawImage:
      type: object
      additionalProperties: false
      required: [data, shape]
      properties:
        data:
          type: string
          format: byte
          description: base64 of height*width*3 bytes, rows top first, RGB interleaved
        shape:
          type: array
          items:
            type: integer
            minimum: 1
          minItems: 3
          maxItems: 3
        dtype:
          type: string
          enum: [uint8]
    NumpyArray:
      description: json-numpy encoding of an ndarray.
      type: object
      required: ["__numpy__", dtype, shape]
      properties:
        __numpy__:
          type: string
          format: byte
        dtype:
          type: string
          example: "<f4"
        shape:
          type: array
          items:
            type: integer
            minimum: 0
    Preference:
      description: Weights over the objectives; overrides preference words in the instruction. Normalised to sum 1.
      oneOf:
        - type: array
          items:
            type: number
            minimum: 0
          minItems: 2
          maxItems: 2
        - type: object
          additionalProperties: false
          required: [efficiency, safety]
          properties:
            efficiency:
              type: number
              minimum: 0
            safety:
              type: number
              minimum: 0
    ActRequest:
      type: object
      additionalProperties: false
      required: [instruction, images]
      properties:
        instruction:
          type: string
          minLength: 1
          maxLength: 1024
          example: open the drawer carefully
          description: A task instruction, optionally with preference words ("carefully", "very quickly") or an override "[w=0.2,0.8]".
        images:
          type: object
          description: Camera name (see /v1/model) to image. Missing cameras are filled with zeros and reported in warnings.
          minProperties: 1
          additionalProperties:
            $ref: "#/components/schemas/Image"
        state:
          type: array
          items:
            type: number
          description: End-effector state (x, y, z, gripper); zeros if omitted.
        preference:
          $ref: "#/components/schemas/Preference"
        keep_ratio:
          type: number
          exclusiveMinimum: true
          minimum: 0
          maximum: 1
          description: Fraction of visual tokens to keep (default --keep, 0.5).
        keep_tokens:
          type: integer
          minimum: 1
          description: An explicit number of visual tokens to keep (exclusive with keep_ratio).
        latency_budget_ms:
          type: number
          exclusiveMinimum: true
          minimum: 0
          description: The server keeps the largest number of tokens whose measured latency meets this budget (capped by keep_ratio / keep_tokens if given).
        seed:
          type: integer
          minimum: 0
          description: Seed of sampling and of the pruning noise; drawn and reported if omitted.
        deterministic:
          type: boolean
          default: true
          description: true returns the mean action; false samples the squashed Gaussian and reports its log-probability.
        resize:
          type: boolean
          default: false
          description: Resize images of another size to the model's instead of answering 422.
        request_id:
          type: string
          maxLength: 128
    ActForm:
      type: object
      description: The ActRequest fields as form parts; images as files named by camera (front, wrist). Numbers as text; state and preference as "a,b,..." or a JSON array.
      required: [instruction]
      properties:
        instruction:
          type: string
        front:
          type: string
          format: binary
        wrist:
          type: string
          format: binary
        state:
          type: string
        preference:
          type: string
        keep_ratio:
          type: string
        keep_tokens:
          type: string
        latency_budget_ms:
          type: string
        seed:
          type: string
        deterministic:
          type: string
        resize:
          type: string
        request_id:
          type: string
    Match:
      type: object
      additionalProperties: false
      required: [text, word, canonical, modifiers, edit_distance, efficiency, span]
      properties:
        text:
          type: string
          description: as written, modifiers included
        word:
          type: string
          description: the vocabulary entry matched
        canonical:
          type: string
          enum: [rapidly, swiftly, balanced, carefully, precisely]
        modifiers:
          type: array
          items:
            type: string
        edit_distance:
          type: integer
          minimum: 0
          maximum: 1
        efficiency:
          type: number
          minimum: 0
          maximum: 1
        span:
          type: array
          items:
            type: integer
            minimum: 0
          minItems: 2
          maxItems: 2
    CameraPruning:
      type: object
      additionalProperties: false
      required: [kept, kept_count, mask]
      properties:
        kept:
          type: array
          description: kept patch indices within this camera, row-major over the patch grid
          items:
            type: integer
            minimum: 0
        kept_count:
          type: integer
          minimum: 0
        mask:
          type: array
          description: the patch grid, rows top first; 1 = kept
          items:
            type: array
            items:
              type: integer
              enum: [0, 1]
    ActResponse:
      type: object
      additionalProperties: false
      required: [request_id, model, actions, chunk, action_dim, deterministic, log_prob, instruction, preference, pruning, seed, timing_ms, warnings]
      properties:
        request_id:
          type: string
        model:
          type: object
          additionalProperties: false
          required: [name, version, hash]
          properties:
            name:
              type: string
            version:
              type: string
            hash:
              type: string
        actions:
          type: array
          description: chunk x action_dim, each in [-1, 1] (dx, dy, dz, grip)
          items:
            type: array
            items:
              type: number
              minimum: -1
              maximum: 1
        chunk:
          type: integer
          minimum: 1
        action_dim:
          type: integer
          minimum: 1
        deterministic:
          type: boolean
        log_prob:
          type: number
          nullable: true
          description: log-probability of the sampled chunk; null for deterministic requests
        instruction:
          type: object
          additionalProperties: false
          required: [input, task]
          properties:
            input:
              type: string
            task:
              type: string
              description: what the policy read (preference words removed)
        preference:
          type: object
          additionalProperties: false
          required: [weights, objectives, by_objective, source, matched]
          properties:
            weights:
              type: array
              items:
                type: number
                minimum: 0
                maximum: 1
            objectives:
              type: array
              items:
                type: string
            by_objective:
              type: object
              additionalProperties:
                type: number
            source:
              type: string
              enum: [words, explicit, default]
            matched:
              type: array
              items:
                $ref: "#/components/schemas/Match"
        pruning:
          type: object
          additionalProperties: false
          required: [k, total_tokens, keep_ratio, budget_source, budget_met, kept_indices, scores, cameras, patch_size, grid, ranking, noise]
          properties:
            k:
              type: integer
              minimum: 1
            total_tokens:
              type: integer
              minimum: 1
            keep_ratio:
              type: number
              minimum: 0
              maximum: 1
            budget_source:
              type: string
              enum: [keep_ratio, keep_tokens, latency_budget, default]
            budget_met:
              type: boolean
            kept_indices:
              type: array
              description: kept token indices over all cameras (camera i holds [i*P, (i+1)*P))
              items:
                type: integer
                minimum: 0
            scores:
              type: array
              description: the scorer's relevance score of every visual token
              items:
                type: number
            cameras:
              type: object
              additionalProperties:
                $ref: "#/components/schemas/CameraPruning"
            patch_size:
              type: integer
            grid:
              type: array
              items:
                type: integer
              minItems: 2
              maxItems: 2
            ranking:
              type: string
              enum: [learned, fastv]
            noise:
              type: object
              additionalProperties: false
              required: [enabled, seed]
              properties:
                enabled:
                  type: boolean
                seed:
                  type: integer
                  minimum: 0
        seed:
          type: integer
          minimum: 0
        timing_ms:
          type: object
          additionalProperties: false
          required: [queue, decode, forward, total, batch_size]
          properties:
            queue:
              type: number
              minimum: 0
            decode:
              type: number
              minimum: 0
            forward:
              type: number
              minimum: 0
              description: the model execution (shared by the whole batch)
            total:
              type: number
              minimum: 0
            batch_size:
              type: integer
              minimum: 1
        warnings:
          type: array
          items:
            type: string
    OpenVlaRequest:
      type: object
      required: [instruction]
      properties:
        instruction:
          type: string
        image:
          oneOf:
            - $ref: "#/components/schemas/NumpyArray"
            - type: array
              items: {}
        full_image:
          $ref: "#/components/schemas/NumpyArray"
        unnorm_key:
          type: string
          nullable: true
        state:
          oneOf:
            - $ref: "#/components/schemas/NumpyArray"
            - type: array
              items:
                type: number
        return_chunk:
          type: boolean
    OpenVlaEncoded:
      type: object
      additionalProperties: false
      required: [encoded]
      properties:
        encoded:
          type: string
          description: the OpenVlaRequest as a JSON string
    ModelInfo:
      type: object
      required: [name, version, hash, path, trained, cameras, state, action, tokens, instruction, objectives, preference_words, preference_vocabulary, evaluation, metadata, forward_ms_by_k, batching, limits]
      properties:
        name:
          type: string
        version:
          type: string
        hash:
          type: string
          description: sha256 of the checkpoint file (of the weights for --init-random)
        path:
          type: string
        trained:
          type: boolean
        architecture:
          type: object
          description: image and patch size, transformer width, layers, heads, action head kind (film or concat)
          properties:
            d_model:
              type: integer
            num_layers:
              type: integer
            head:
              type: string
              enum: [film, concat]
        cameras:
          type: array
          items:
            type: object
            required: [name, height, width, channels, encodings]
            properties:
              name:
                type: string
              height:
                type: integer
              width:
                type: integer
              channels:
                type: integer
              encodings:
                type: array
                items:
                  type: string
        state:
          type: object
          required: [dim, names]
          properties:
            dim:
              type: integer
            names:
              type: array
              items:
                type: string
        action:
          type: object
          required: [dim, chunk, low, high, names]
          properties:
            dim:
              type: integer
            chunk:
              type: integer
            low:
              type: number
            high:
              type: number
            names:
              type: array
              items:
                type: string
        tokens:
          type: object
          required: [patch_size, per_camera, total, keep_ratio_min, keep_ratio_max, default_keep_ratio]
          properties:
            patch_size:
              type: integer
            per_camera:
              type: integer
            total:
              type: integer
            keep_ratio_min:
              type: number
            keep_ratio_max:
              type: number
            default_keep_ratio:
              type: number
        instruction:
          type: object
          required: [max_tokens, vocabulary_size, max_bytes]
          properties:
            max_tokens:
              type: integer
            vocabulary_size:
              type: integer
            max_bytes:
              type: integer
        objectives:
          type: array
          items:
            type: string
        preference_words:
          type: array
          description: the five MO-VLA words and their weights
          items:
            type: object
            required: [word, weights]
            properties:
              word:
                type: string
              weights:
                type: array
                items:
                  type: number
        preference_vocabulary:
          type: array
          description: every word and phrase the parser knows
          items:
            type: object
            required: [word, canonical, weights]
            properties:
              word:
                type: string
              canonical:
                type: string
              weights:
                type: array
                items:
                  type: number
        evaluation:
          description: the checkpoint manifest's evaluation summary, or null
          nullable: true
          type: object
        metadata:
          description: the checkpoint manifest (JSON), or its raw text
          oneOf:
            - type: object
            - type: string
        forward_ms_by_k:
          type: array
          description: measured single-request forward latency per kept-token count
          items:
            type: object
            required: [k, forward_ms]
            properties:
              k:
                type: integer
              forward_ms:
                type: number
        batching:
          type: object
          required: [enabled, max_batch, max_wait_us, workers, queue_capacity]
          properties:
            enabled:
              type: boolean
            max_batch:
              type: integer
            max_wait_us:
              type: integer
            workers:
              type: integer
            queue_capacity:
              type: integer
        limits:
          type: object
          required: [max_body_bytes, max_image_side]
          properties:
            max_body_bytes:
              type: integer
            max_image_side:
              type: integer
