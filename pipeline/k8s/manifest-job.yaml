# Builds manifest.json once every index of lodestar-generate has succeeded:
#   kubectl wait --for=condition=complete job/lodestar-generate --timeout=24h && kubectl apply -f pipeline/k8s/manifest-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: lodestar-manifest
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: manifest
          image: ghcr.io/example/lodestar:latest
          args: ["shards", "index", "/data/dataset"]
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: lodestar-datasets }
