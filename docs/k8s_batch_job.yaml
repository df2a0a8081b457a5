# Kubernetes Indexed Job running `unipose9d batch` in 8 shards (docs/BATCH.md).
# Image: built from the repository's Dockerfile (runtime image with only the binary and the
# compiled-in default model) and pushed to your registry:
#   docker build -t registry.example.com/unipose9d:0.1.0 . && docker push registry.example.com/unipose9d:0.1.0
# Each pod uses 8 CPUs: the CPU request and limit are 8 and batch runs 8 worker threads
# (--threads 8, RAYON_NUM_THREADS=8), so rayon does not start one thread per node core.
# Other weights: mount them and add --weights /models/W.safetensors (or set UNIPOSE9D_WEIGHTS).
# Each pod gets JOB_COMPLETION_INDEX from Kubernetes; UNIPOSE9D_SHARD_COUNT must equal
# `completions`. Pods write to a shared ReadWriteMany volume; a restarted pod resumes its file.
# `kubectl apply -f k8s_batch_job.yaml` creates both Jobs; the merge Job retries until every shard
# has written its .done marker, then runs `unipose9d merge`. (Alternatively apply only the first
# Job, `kubectl wait --for=condition=complete job/unipose9d-batch`, then run the merge by hand.)
apiVersion: batch/v1
kind: Job
metadata:
  name: unipose9d-batch
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: batch
          image: registry.example.com/unipose9d:0.1.0
          # K = JOB_COMPLETION_INDEX (set by Kubernetes), N = UNIPOSE9D_SHARD_COUNT.
          command: ["sh", "-c",
                    "unipose9d batch --dataset /data/real275/real_test --format nocs --threads 8 --quiet --out /results/shard_${JOB_COMPLETION_INDEX}.jsonl && touch /results/shard_${JOB_COMPLETION_INDEX}.done"]
          env:
            - name: UNIPOSE9D_SHARD_COUNT
              value: "8"
            - name: RAYON_NUM_THREADS
              value: "8"
          resources:
            requests: {cpu: "8", memory: 8Gi}
            limits: {cpu: "8", memory: 8Gi}
          volumeMounts:
            - {name: data, mountPath: /data, readOnly: true}
            - {name: results, mountPath: /results}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: datasets}
        - name: results
          persistentVolumeClaim: {claimName: unipose9d-results}
---
# Merges the shards once all of them exist and are complete (each shard writes
# /results/shard_K.done after its batch run exits 0, see the command above).
apiVersion: batch/v1
kind: Job
metadata:
  name: unipose9d-merge
spec:
  backoffLimit: 100
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: merge
          image: registry.example.com/unipose9d:0.1.0
          env:
            - name: RAYON_NUM_THREADS
              value: "1"
          resources:
            requests: {cpu: "1", memory: 2Gi}
            limits: {cpu: "1", memory: 2Gi}
          command: ["sh", "-c",
                    "n=$(ls /results/shard_*.done 2>/dev/null | wc -l); [ \"$n\" -eq 8 ] || { echo \"$n/8 shards done\"; sleep 60; exit 1; }; unipose9d merge /results/results.jsonl /results/shard_*.jsonl"]
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: unipose9d-results}
