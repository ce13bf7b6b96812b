# A Monte Carlo study as a Kubernetes Indexed Job (docs/array-jobs.md): 50
# pods, pod K (0-based, $JOB_COMPLETION_INDEX) runs slice K+1 of 50 of the
# seeds into a shared volume; a failed index is retried up to 3 times. Once
# the Job is complete, merge the slices (docs/array-jobs.md):
#   kubectl wait --for=condition=complete --timeout=24h job/hmc-monte-carlo
#   hmc experiment merge /results/slices/* --out /results/merged   # in a pod on the volume
# The image is any with `hmc` on PATH; the claim `hmc-results` any shared volume.
apiVersion: batch/v1
kind: Job
metadata:
  name: hmc-monte-carlo
spec:
  completionMode: Indexed
  completions: 50
  parallelism: 10
  backoffLimitPerIndex: 3
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: slice
          image: hmc:latest
          command: ["sh", "-c"]
          args:
            - >-
              k=$((JOB_COMPLETION_INDEX + 1)) &&
              hmc experiment monte-carlo --trials 10000 --shard "$k/50"
              --out "/results/slices/$k"
          resources:
            requests: {cpu: "2", memory: 1Gi}
          volumeMounts:
            - {name: results, mountPath: /results}
      volumes:
        - name: results
          persistentVolumeClaim: {claimName: hmc-results}
