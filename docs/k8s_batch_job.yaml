# Kubernetes Indexed Job running `unipose9d batch` in 8 shards (docs/BATCH.md).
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
          image: registry.example.com/unipose9d:latest
          # K = JOB_COMPLETION_INDEX (set by Kubernetes), N = UNIPOSE9D_SHARD_COUNT.
          command: ["sh", "-c",
                    "unipose9d batch --dataset /data/real275/real_test --format nocs --weights /models/unipose9d.safetensors --quiet --out /results/shard_${JOB_COMPLETION_INDEX}.jsonl && touch /results/shard_${JOB_COMPLETION_INDEX}.done"]
          env:
            - name: UNIPOSE9D_SHARD_COUNT
              value: "8"
          resources:
            requests: {cpu: "8", memory: 8Gi}
            limits: {memory: 8Gi}
          volumeMounts:
            - {name: data, mountPath: /data, readOnly: true}
            - {name: models, mountPath: /models, readOnly: true}
            - {name: results, mountPath: /results}
      volumes:
        - name: data
          persistentVolumeClaim: {claimName: datasets}
        - name: models
          persistentVolumeClaim: {claimName: models}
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
          image: registry.example.com/unipose9d:latest
          command: ["sh", "-c",
                    "n=$(ls /results/shard_*.done 2>/dev/null | wc -l); [ \"$n\" -eq 8 ] || { echo \"$n/8 shards done\"; sleep 60; exit 1; }; unipose9d merge /results/results.jsonl /results/shard_*.jsonl"]
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: unipose9d-results}
