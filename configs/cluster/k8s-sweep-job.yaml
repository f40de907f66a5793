# batchsim sweep as a Kubernetes Indexed Job: one shard per completion index
# (docs/SWEEPS.md). Pod K gets JOB_COMPLETION_INDEX=K and runs the plan's runs
# with index i mod N == K, N = BATCHSIM_SHARDS (keep it equal to `completions`).
# All pods write to one ReadWriteMany volume; a retried or re-created index
# skips the runs already complete there. A pod exits 1 when some of its runs
# failed (its index is retried), 2 on bad input. An evicted or deleted pod gets
# SIGTERM: batchsim saves its running runs' checkpoints within the grace period
# and exits 143, and the retried index continues them (--resume-incomplete).
#
#   kubectl apply -f configs/cluster/k8s-sweep-job.yaml
#   # when done:  batchsim report /results/paper --out /results/paper/report.md
apiVersion: batch/v1
kind: Job
metadata:
  name: batchsim-sweep-paper
spec:
  completionMode: Indexed
  completions: 15          # shard count N
  parallelism: 15          # pods running at once
  backoffLimitPerIndex: 2  # retries per shard (Kubernetes ≥ 1.29; else use backoffLimit)
  maxFailedIndexes: 15
  template:
    spec:
      restartPolicy: Never
      terminationGracePeriodSeconds: 120   # time to save checkpoints after SIGTERM
      containers:
        - name: sweep
          image: batchsim:latest   # an image holding the batchsim binary and configs/
          command:
            - batchsim
            - sweep
            - configs/sweeps/paper.toml
            - --out
            - /results/paper
            - --threads
            - "8"
            - --quiet
            - --resume-incomplete
          env:
            - name: BATCHSIM_SHARDS
              value: "15"          # = completions
          resources:
            requests:
              cpu: "8"
              memory: 8Gi
            limits:
              memory: 8Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: batchsim-results   # ReadWriteMany
