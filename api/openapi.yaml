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
  - name: evaluations
    description: evaluation jobs over the benchmark, renders and training curves for the dashboard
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
        "411":
          $ref: "#/components/responses/LengthRequired"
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
        "411":
          $ref: "#/components/responses/LengthRequired"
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
        "411":
          $ref: "#/components/responses/LengthRequired"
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
  /v1/evaluations:
    post:
      tags: [evaluations]
      operationId: createEvaluation
      summary: Submit an evaluation grid (tasks x perturbations x keep ratios x preferences x episodes)
      description: |
        The job runs headless MuJoCo on low-priority worker threads, one job at a time, with the
        server's loaded policy. Every finished episode is stored (SQLite under --data-dir) before it
        counts; a server killed mid-job resumes the job on its next start from the stored episodes.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/EvaluationRequest"
      responses:
        "202":
          description: Queued. `Location` names the job.
          headers:
            Location:
              schema:
                type: string
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Evaluation"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "411":
          $ref: "#/components/responses/LengthRequired"
        "413":
          $ref: "#/components/responses/TooLarge"
        "415":
          $ref: "#/components/responses/UnsupportedMediaType"
        "422":
          $ref: "#/components/responses/BadGrid"
        "429":
          $ref: "#/components/responses/JobQueueFull"
        "503":
          $ref: "#/components/responses/Unavailable"
    get:
      tags: [evaluations]
      operationId: listEvaluations
      summary: Every job, newest first (without results)
      responses:
        "200":
          description: The jobs.
          content:
            application/json:
              schema:
                type: object
                additionalProperties: false
                required: [evaluations]
                properties:
                  evaluations:
                    type: array
                    items:
                      $ref: "#/components/schemas/Evaluation"
        "401":
          $ref: "#/components/responses/Unauthorized"
  /v1/evaluations/{id}:
    parameters:
      - $ref: "#/components/parameters/JobId"
    get:
      tags: [evaluations]
      operationId: getEvaluation
      summary: Status, progress with ETA, and results (partial while running)
      responses:
        "200":
          description: The job with its results.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Evaluation"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
    delete:
      tags: [evaluations]
      operationId: cancelEvaluation
      summary: Cancel a queued or running job (a running one stops between episodes)
      responses:
        "200":
          description: The job, with status `cancelled`, or its final status if it had already ended.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Evaluation"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
  /v1/evaluations/{id}/results.csv:
    parameters:
      - $ref: "#/components/parameters/JobId"
    get:
      tags: [evaluations]
      operationId: getEvaluationCsv
      summary: The results as CSV, one row per cell
      responses:
        "200":
          description: |
            Header `task,perturbation,keep_ratio,preference,w_efficiency,w_safety,episodes,successes,
            success_rate,ci95_low,ci95_high,return_efficiency,return_safety,mean_length,mean_kept_tokens,
            policy_errors,return_efficiency_sd,return_safety_sd` (the two sample standard deviations
            come last, after the columns older clients read).
          content:
            text/csv:
              schema:
                type: string
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
  /v1/evaluations/{id}/episodes:
    parameters:
      - $ref: "#/components/parameters/JobId"
    get:
      tags: [evaluations]
      operationId: listEvaluationEpisodes
      summary: Every finished episode of the job
      responses:
        "200":
          description: Episodes in grid order (`n` = cell x episodes + episode).
          content:
            application/json:
              schema:
                type: object
                additionalProperties: false
                required: [episodes]
                properties:
                  episodes:
                    type: array
                    items:
                      $ref: "#/components/schemas/EvaluationEpisode"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
  /v1/evaluations/{id}/episodes/{n}/video:
    parameters:
      - $ref: "#/components/parameters/JobId"
      - name: n
        in: path
        required: true
        description: The episode number `n` of the episodes list.
        schema:
          type: integer
          minimum: 0
    get:
      tags: [evaluations]
      operationId: getEpisodeVideo
      summary: The episode's video - front and wrist views side by side (WebM, VP8)
      responses:
        "200":
          description: The video.
          content:
            video/webm:
              schema:
                type: string
                format: binary
        "206":
          description: A byte range of the video (Range requests, as browsers send).
          content:
            video/webm:
              schema:
                type: string
                format: binary
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
  /v1/render:
    post:
      tags: [evaluations]
      operationId: renderTask
      summary: A task's first frame for a seed and perturbation, as the PNGs /v1/act takes
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/RenderRequest"
      responses:
        "200":
          description: Front and wrist images at the policy's size, the canonical instruction and the state.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/RenderResponse"
        "400":
          $ref: "#/components/responses/BadRequest"
        "401":
          $ref: "#/components/responses/Unauthorized"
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
  /v1/tasks:
    get:
      tags: [evaluations]
      operationId: listTasks
      summary: Suites, tasks with their canonical instructions, perturbation kinds
      responses:
        "200":
          description: The benchmark.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Tasks"
        "401":
          $ref: "#/components/responses/Unauthorized"
  /v1/training:
    get:
      tags: [evaluations]
      operationId: getTraining
      summary: The training curves of the run that produced the loaded checkpoint
      description: |
        The run folder is --runs-dir, else the `run_dir` of the checkpoint's manifest
        (`models/<name>.json`), else the checkpoint's own folder; its `metrics.jsonl` lines are
        returned as objects (thinned to at most 5000 rows).
      responses:
        "200":
          description: The run's metrics.
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Training"
        "401":
          $ref: "#/components/responses/Unauthorized"
        "404":
          $ref: "#/components/responses/NotFound"
        "503":
          $ref: "#/components/responses/Unavailable"
  /dashboard/{file}:
    get:
      tags: [ops]
      operationId: getDashboardAsset
      summary: A static file of the dashboard (html, js, css, svg, png, json)
      security: []
      parameters:
        - name: file
          in: path
          required: true
          description: A path below the dashboard folder; `..` and hidden names are refused with 404.
          schema:
            type: string
      responses:
        "200":
          description: The file, with its content type.
          content:
            text/html:
              schema:
                type: string
            text/javascript:
              schema:
                type: string
            text/css:
              schema:
                type: string
            image/svg+xml:
              schema:
                type: string
            image/png:
              schema:
                type: string
                format: binary
            application/json:
              schema: {}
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
  parameters:
    JobId:
      name: id
      in: path
      required: true
      description: The job id, `e-<hex>`.
      schema:
        type: string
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
    LengthRequired:
      description: A chunked body (Transfer-Encoding chunked) is refused before it is read, and a request with no body at all is told so; send a Content-Length.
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
    BadGrid:
      description: A well-formed grid that cannot run - an unknown task or suite, a bad perturbation, keep ratio or preference, episodes out of 1..200, a grid over 20000 episodes.
      content:
        application/json:
          schema:
            $ref: "#/components/schemas/Error"
    JobQueueFull:
      description: Too many evaluation jobs are waiting (--eval-queue); retry after Retry-After seconds.
      headers:
        Retry-After:
          schema:
            type: integer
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
                - not_implemented_error
                - unavailable_error
                - timeout_error
                - server_error
            message:
              type: string
            request_id:
              type: string
              description: >-
                On a 500 (an error of the server's own): the id under which the server's log
                holds the details; also sent as X-Request-Id. The message does not repeat them.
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
          description: the metadata stored in the checkpoint (JSON), or its raw text
          oneOf:
            - type: object
            - type: string
        manifest:
          description: the manifest beside the checkpoint (models/<name>.json; recipe, commit, seeds, evaluation), null without one
          nullable: true
          type: object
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
    EvaluationRequest:
      type: object
      additionalProperties: false
      description: Give exactly one of `tasks` and `suite`.
      properties:
        name:
          type: string
          maxLength: 200
          description: A label for the job.
        tasks:
          type: array
          items:
            type: string
          minItems: 1
          maxItems: 32
          example: [drawer-open, button-press]
        suite:
          type: string
          enum: [mw8, goal, all]
        perturbations:
          type: array
          description: '"none", "kind:severity" (kinds light, background, layout, camera, distractor; severity 1-5), or kinds joined with "+" into one combined perturbation. Default ["none"].'
          items:
            type: string
          minItems: 1
          maxItems: 32
          example: [none, "light:3", "light:3+layout:1"]
        keep_ratios:
          type: array
          description: Default [0.5].
          items:
            type: number
            minimum: 0
            exclusiveMinimum: true
            maximum: 1
          minItems: 1
          maxItems: 32
        preferences:
          type: array
          description: Preference words ("carefully", "very rapidly") or weight pairs [efficiency, safety]. Default ["balanced"].
          items:
            oneOf:
              - type: string
              - type: array
                items:
                  type: number
                  minimum: 0
                minItems: 2
                maxItems: 2
          minItems: 1
          maxItems: 32
          example: [balanced, carefully, [0.3, 0.7]]
        episodes:
          type: integer
          minimum: 1
          maximum: 200
          description: Episodes per cell (default 5); episode i of every cell uses seed + i.
        seed:
          type: integer
          minimum: 0
          description: Default 1000000 (held out from the demonstration seeds).
        videos:
          description: >-
            Which episodes to record as video: a count per cell (the first ones; default 0),
            "failures" (every episode that fails, policy errors included), or both as
            {"first": N, "failures": true}. Recording failures renders every episode and keeps
            the failed ones' files; an episode with a video costs more (200-step episodes took
            4.3-5.4 s with one and 1.5-2.0 s without, in server/README.md's measurement).
          oneOf:
            - type: integer
              minimum: 0
              maximum: 200
            - type: string
              enum: [failures]
            - type: object
              additionalProperties: false
              properties:
                first:
                  type: integer
                  minimum: 0
                  maximum: 200
                failures:
                  type: boolean
        overlay:
          type: boolean
          description: Outline the kept visual tokens on the videos (default false; not for a remote policy).
        policy:
          $ref: "#/components/schemas/RemotePolicyRequest"
    RemotePolicyRequest:
      type: object
      additionalProperties: false
      required: [url]
      description: Evaluate a policy served elsewhere instead of this server's model (docs/remote-policies.md).
        Refused with 422 unless the URL's host is in the server's --allow-policy-host list; checked before any
        connection is made. Redirects are not followed. Header values and the URL's query are used for the calls
        but never stored, shown or logged (a job that had them cannot resume after a restart).
      properties:
        url:
          type: string
          maxLength: 2048
          description: http(s)://host[:port][/prefix][?query]; /v1/act (sieve) or /act (openvla) is appended to the path.
          example: "http://policy-box:8000"
        protocol:
          type: string
          enum: [sieve, openvla]
          description: Sieve's POST /v1/act, or OpenVLA's POST /act with json-numpy bodies (default sieve).
        headers:
          type: object
          description: Sent with every call (e.g. Authorization); never echoed back.
          additionalProperties:
            type: string
        timeout_ms:
          type: integer
          minimum: 1
          maximum: 600000
          description: Per-try timeout of a call (default 10000).
        retries:
          type: integer
          minimum: 0
          maximum: 10
          description: Tries after the first on connection errors, timeouts, 408, 429 and 5xx (default 2).
        action_map:
          type: string
          enum: [auto, sieve, xyz-rpy-grip, xyz-rpy-grip01, xyz-rpy-closegrip]
          description: How the remote's actions map onto (dx, dy, dz, grip) (default auto).
        image_size:
          type: integer
          minimum: 0
          maximum: 512
          description: Frame side sent (0, the default, asks a Sieve remote's /v1/model, else 64).
        oft:
          type: boolean
          description: OpenVLA-OFT keys (full_image, wrist_image, state, return_chunk).
        unnorm_key:
          type: string
        max_consecutive_errors:
          type: integer
          minimum: 1
          description: Episodes in a row with a policy error before the job fails (default 5).
    RemotePolicy:
      type: object
      additionalProperties: false
      required: [url, protocol, header_names, timeout_ms, retries, action_map, max_consecutive_errors, credentials]
      description: A job's remote policy as stored and shown, without credentials.
      properties:
        url:
          type: string
          description: Without its query string.
        protocol:
          type: string
          enum: [sieve, openvla]
        header_names:
          type: array
          items:
            type: string
        timeout_ms:
          type: integer
        retries:
          type: integer
        action_map:
          type: string
        max_consecutive_errors:
          type: integer
        image_size:
          type: integer
        oft:
          type: boolean
        unnorm_key:
          type: string
        credentials:
          type: boolean
          description: Whether the request had headers or a URL query, which are kept in memory only.
    LabelledPreference:
      type: object
      additionalProperties: false
      required: [label, w]
      properties:
        label:
          type: string
        w:
          type: array
          description: (efficiency, safety), summing to 1.
          items:
            type: number
          minItems: 2
          maxItems: 2
    EvaluationGrid:
      type: object
      additionalProperties: false
      required: [tasks, perturbations, keep_ratios, preferences, episodes, seed, videos, overlay]
      properties:
        tasks:
          type: array
          items:
            type: string
        perturbations:
          type: array
          description: Canonical form, kinds joined by "+" ("light:3+layout:1"); "," is accepted on input.
          items:
            type: string
        keep_ratios:
          type: array
          items:
            type: number
        preferences:
          type: array
          items:
            $ref: "#/components/schemas/LabelledPreference"
        episodes:
          type: integer
        seed:
          type: integer
        videos:
          type: integer
          description: The first episodes of each cell recorded.
        video_failures:
          type: boolean
          description: Every failed episode recorded too.
        overlay:
          type: boolean
        exec_steps:
          type: integer
          description: Actions executed per predicted chunk.
        policy:
          $ref: "#/components/schemas/RemotePolicy"
    EvaluationCell:
      type: object
      additionalProperties: false
      required: [task, perturbation, keep_ratio, preference, episodes, successes, success_rate, ci95, returns, mean_length]
      properties:
        task:
          type: string
        perturbation:
          type: string
        keep_ratio:
          type: number
        preference:
          $ref: "#/components/schemas/LabelledPreference"
        episodes:
          type: integer
        successes:
          type: integer
        success_rate:
          type: number
        ci95:
          type: array
          description: 95% Wilson interval of the success rate.
          items:
            type: number
          minItems: 2
          maxItems: 2
        returns:
          type: array
          description: Mean episode returns (efficiency, safety).
          items:
            type: number
          minItems: 2
          maxItems: 2
        returns_sd:
          type: array
          description: Sample standard deviations of the episode returns (efficiency, safety); 0 for
            a cell of fewer than two episodes. A mean's standard error is its deviation over the
            square root of `episodes`.
          items:
            type: number
            minimum: 0
          minItems: 2
          maxItems: 2
        mean_length:
          type: number
        mean_kept_tokens:
          type: number
        policy_errors:
          type: integer
          description: Episodes whose (remote) policy call failed after its retries; not in `episodes`,
            `successes` or the means.
        failed_seeds:
          type: array
          description: Seeds of the episodes that failed, ascending; each replays that episode
            (the episode seed is the grid's first seed plus the episode's index in its cell).
          items:
            type: integer
            minimum: 0
    EvaluationFront:
      type: object
      additionalProperties: false
      required: [task, perturbation, keep_ratio, points, labels, hypervolume, expected_utility, reference]
      properties:
        task:
          type: string
        perturbation:
          type: string
        keep_ratio:
          type: number
        points:
          type: array
          description: One (efficiency, safety) point per preference with finished episodes.
          items:
            type: array
            items:
              type: number
            minItems: 2
            maxItems: 2
        labels:
          type: array
          items:
            type: string
        hypervolume:
          type: number
          description: Exact 2-D hypervolume of the Pareto-filtered points above `reference`.
        expected_utility:
          type: number
          description: Mean over 50 equally spaced weights of the best weighted return.
        reference:
          type: array
          items:
            type: number
          minItems: 2
          maxItems: 2
    EvaluationResults:
      type: object
      additionalProperties: false
      required: [cells, fronts]
      properties:
        cells:
          type: array
          items:
            $ref: "#/components/schemas/EvaluationCell"
        fronts:
          type: array
          description: Per (task, perturbation, keep ratio), the front over preferences.
          items:
            $ref: "#/components/schemas/EvaluationFront"
        policy_errors:
          type: integer
          description: Episodes of the job that ended with a policy error, over all cells.
        objectives:
          type: array
          items:
            type: string
        hypervolume_reference:
          type: array
          items:
            type: number
        expected_utility_weights:
          type: string
        preference_steps:
          type: array
          description: With two preferences or more, each neighbouring pair of the grid's preferences
            (per perturbation and keep ratio) compared on the same seeds. Per task, the mean of
            R(to) - R(from) over the episodes both cells finished; then the mean over tasks, with one
            standard error, sqrt(sum of each task's variance of that mean) / tasks.
          items:
            $ref: "#/components/schemas/PreferenceStep"
    PreferenceStep:
      type: object
      additionalProperties: false
      required: [perturbation, keep_ratio, from, to, pairs, tasks, mean, se]
      properties:
        perturbation:
          type: string
        keep_ratio:
          type: number
        from:
          type: string
          description: The first preference's label.
        to:
          type: string
        pairs:
          type: integer
          description: Episode pairs in all.
        tasks:
          type: integer
          description: Tasks with at least one pair.
        mean:
          type: array
          description: (efficiency, safety), to minus from.
          items:
            type: number
          minItems: 2
          maxItems: 2
        se:
          type: array
          items:
            type: number
            minimum: 0
          minItems: 2
          maxItems: 2
    Evaluation:
      type: object
      additionalProperties: false
      required: [id, name, status, created, started, finished, grid, progress, error]
      properties:
        id:
          type: string
          pattern: "^e-[0-9a-f]+$"
        name:
          type: string
        status:
          type: string
          enum: [queued, running, done, cancelled, failed]
        created:
          type: string
          format: date-time
        started:
          type: string
          format: date-time
          nullable: true
        finished:
          type: string
          format: date-time
          nullable: true
        grid:
          $ref: "#/components/schemas/EvaluationGrid"
        policy:
          type: object
          additionalProperties: false
          required: [kind]
          description: Which policy the job evaluates; "local" is this server's model.
          properties:
            kind:
              type: string
              enum: [local, remote]
            url:
              type: string
            protocol:
              type: string
              enum: [sieve, openvla]
        progress:
          type: object
          additionalProperties: false
          required: [done, total, eta_s]
          properties:
            done:
              type: integer
            total:
              type: integer
            eta_s:
              type: number
              nullable: true
              description: Seconds left, from the mean episode time of this run; null until known.
        error:
          type: string
          nullable: true
        results:
          $ref: "#/components/schemas/EvaluationResults"
    EvaluationEpisode:
      type: object
      additionalProperties: false
      required: [n, cell, episode, task, perturbation, keep_ratio, preference, success, length, returns, video]
      properties:
        n:
          type: integer
        cell:
          type: integer
        episode:
          type: integer
        seed:
          type: integer
        task:
          type: string
        perturbation:
          type: string
        keep_ratio:
          type: number
        preference:
          $ref: "#/components/schemas/LabelledPreference"
        success:
          type: boolean
        length:
          type: integer
        returns:
          type: array
          items:
            type: number
          minItems: 2
          maxItems: 2
        mean_kept_tokens:
          type: number
        seconds:
          type: number
          description: Wall time of the episode.
        video:
          type: boolean
        replica:
          type: string
          description: The server process that ran the episode (sieve serve --replica; several share a
            PostgreSQL job store). Empty for episodes stored before job-store schema 3.
        policy_error:
          type: string
          nullable: true
          description: Why the policy's call failed (the episode has no verdict); null for an episode that ran.
    RenderRequest:
      type: object
      additionalProperties: false
      required: [task]
      properties:
        task:
          type: string
          example: drawer-open
        seed:
          type: integer
          minimum: 0
          description: Initial-state seed (default 0).
        perturbation:
          type: string
          description: As in an evaluation grid (default "none").
    RenderResponse:
      type: object
      additionalProperties: false
      required: [task, seed, perturbation, instruction, state, size, images]
      properties:
        task:
          type: string
        seed:
          type: integer
        perturbation:
          type: string
        instruction:
          type: string
          description: The task's canonical instruction.
        state:
          type: array
          description: End-effector state (x, y, z, gripper) for /v1/act.
          items:
            type: number
        size:
          type: integer
        images:
          type: object
          additionalProperties: false
          required: [front, wrist]
          properties:
            front:
              type: string
              description: base64 PNG
            wrist:
              type: string
              description: base64 PNG
    Tasks:
      type: object
      additionalProperties: false
      required: [suites, tasks, perturbations]
      properties:
        suites:
          type: object
          additionalProperties:
            type: array
            items:
              type: string
        tasks:
          type: array
          items:
            type: object
            additionalProperties: false
            required: [name, suite, instruction]
            properties:
              name:
                type: string
              suite:
                type: string
              instruction:
                type: string
              horizon:
                type: integer
        perturbations:
          type: array
          items:
            type: string
        severities:
          type: array
          items:
            type: integer
    Training:
      type: object
      additionalProperties: false
      required: [run, stage, metrics]
      properties:
        run:
          type: string
        stage:
          type: string
          nullable: true
        rows:
          type: integer
        stride:
          type: integer
        skipped_lines:
          type: integer
        metrics:
          type: array
          items:
            type: object
